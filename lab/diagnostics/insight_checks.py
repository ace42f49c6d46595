"""The inspector's insight views checked over many rooms of one agent (issue 33): the figures docs/app.md quotes.

For each room (the served agent's own policy, ``--steps`` steps of a colour-question episode):

* attribution: the M frames most attributed (one frame blanked at a time, :mod:`app.insight.attribution`) are
  blanked together, and so are M random frames (``--draws`` draws); the drop of P(right answer) is reported for
  the attribution of P(right answer) (``delta_truth``) and of P(top answer) (``delta``);
* imagination: SimCore's error from the agent's own state and from another room's, a full turn on the spot
  (:mod:`app.insight.imagination`; SimCore agents only).

    python -m lab.diagnostics.insight_checks --rooms 12 --steps 30 --json
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

from app.agent import checkpoint_agent
from app.insight import attribution as attribution_view
from app.insight import imagination as imagination_view
from app.insight.room_copy import RoomWorker
from app.questions import check_question
from app.sessions import SessionManager
from app.settings import ServerSettings, default_checkpoint


def check_room(agent: Any, manager: SessionManager, worker: RoomWorker, seed: int, args: argparse.Namespace) -> dict:
    """One room's figures."""
    rng = np.random.default_rng(seed)
    session = manager.create(seed=seed, level="color")
    try:
        for _ in range(args.steps):
            session.control("step")
            session.wait_idle()
        snap = session.snapshot()
        question = check_question(snap.suggested_question, agent.vocab)
        truth = session.ground_truth(question, snap)
        right = agent.vocab.answers.index(truth)
        kept = session.history.steps()

        def job(room: Any) -> dict:
            att = attribution_view.attribute(agent, room, kept, snap.step, question.ids, session.probe)
            steps, before = attribution_view.window(kept, snap.step)
            frames = attribution_view.kept_frames(room, steps)
            clean = att.probabilities[0]
            top = int(clean.argmax())
            n, out = len(steps), {"seed": seed, "p_right": float(clean[right]), "top_is_right": top == right}
            for name, target in (("by_truth", right), ("by_top", top)):
                order = np.argsort(att.probabilities[1:, target] - clean[target])[: args.blanked]
                masks = [np.isin(np.arange(n), order)]
                masks += [np.isin(np.arange(n), rng.choice(n, args.blanked, replace=False)) for _ in range(args.draws)]
                final = attribution_view.rerun_blanked(agent, frames, steps, before, np.stack(masks))
                p = agent.answer_probabilities_of_states(final, question.ids, session.probe).numpy()[:, right]
                out[name] = {
                    "attributed_drop": float(clean[right] - p[0]),
                    "random_drop": float(np.mean(clean[right] - p[1:])),
                }
            if agent.generative is not None:
                turn = imagination_view.parse_actions(None, None, agent.env_config.agent.turn_step)
                im = imagination_view.imagine(agent, room, snap, turn, samples=args.samples).describe()
                out["imagination"] = {**im["mean"], "state_gain": im["state_gain"]}
            return out

        return worker.run(agent.env_config, job, timeout=600)
    finally:
        manager.close(session.id)


def summarise(rooms: list[dict]) -> dict:
    out: dict[str, Any] = {"rooms": len(rooms), "top_is_right": sum(r["top_is_right"] for r in rooms)}
    for name in ("by_truth", "by_top"):
        a = np.array([r[name]["attributed_drop"] for r in rooms])
        b = np.array([r[name]["random_drop"] for r in rooms])
        out[name] = {"attributed_drop": float(a.mean()), "random_drop": float(b.mean()), "wins": int((a > b).sum())}
    if rooms and "imagination" in rooms[0]:
        keys = rooms[0]["imagination"]
        out["imagination"] = {k: float(np.mean([r["imagination"][k] for r in rooms])) for k in keys}
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=default_checkpoint(), help="the agent (default: the served one)")
    parser.add_argument("--rooms", type=int, default=12, help="rooms (seeds 100, 101, ...)")
    parser.add_argument("--steps", type=int, default=30, help="steps of the agent's own policy in each")
    parser.add_argument("--blanked", type=int, default=3, help="frames blanked together (M)")
    parser.add_argument("--draws", type=int, default=20, help="random draws of M frames per room")
    parser.add_argument("--samples", type=int, default=4, help="ConvDRAW draws per imagined frame")
    parser.add_argument("--json", action="store_true", help="print every room's figures as JSON")
    args = parser.parse_args(argv)
    agent = checkpoint_agent(args.checkpoint)
    manager = SessionManager(agent, ServerSettings(start_playing=False, auto_next=False, seed=0))
    worker = RoomWorker()
    try:
        rooms = [check_room(agent, manager, worker, 100 + i, args) for i in range(args.rooms)]
    finally:
        worker.close()
        manager.shutdown()
    report = {"checkpoint": agent.name, "steps": args.steps, "blanked": args.blanked, **summarise(rooms)}
    print(json.dumps({**report, "per_room": rooms} if args.json else report, indent=1))
    return report


if __name__ == "__main__":
    main()
