"""Blanking the frames the attribution names lowers P(right answer) more than blanking as many random frames
(issue 33, item 4), on the served agent (the shipped SimCore checkpoint, its post-hoc probe), over a few rooms.

In each room the agent plays a short stretch of its own episode; at its last step ``GET .../attribution``'s
per-step change in P(right answer) (``delta_truth``, one frame blanked at a time) names the M most attributed
frames.  Those M are then blanked *together*, and so are M frames drawn at random (several draws): the drop of
P(right answer) with the attributed ones must be larger on average over the rooms.  Blanking together is not what
the attribution measured (one at a time), so the test can fail where single-frame effects do not add up.

The attribution of P(*top* answer) is a different matter: where the probe's top answer is wrong (most rooms for the
shipped agent's colour questions, about a quarter right), blanking the frames that support it lowers the wrong
answer and *raises* the right one; docs/app.md reports both.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.agent import checkpoint_agent
from app.insight import attribution as attribution_view
from app.insight.room_copy import RoomWorker
from app.questions import check_question
from app.sessions import SessionManager
from app.settings import ServerSettings, default_checkpoint

pytestmark = pytest.mark.usefixtures("one_thread")
CHECKPOINT = default_checkpoint()
if CHECKPOINT is None:
    pytest.skip("the shipped checkpoint is not in this checkout", allow_module_level=True)
ROOMS = range(100, 105)
STEPS = 20
BLANKED = 3
RANDOM_DRAWS = 10


def drops_in_room(agent, manager, worker, seed: int, rng: np.random.Generator) -> tuple[float, float]:
    """P(right answer)'s drop when the M most attributed frames are blanked, and its mean over random M."""
    session = manager.create(seed=seed, level="color")
    try:
        for _ in range(STEPS):
            session.control("step")
            session.wait_idle()
        snap = session.snapshot()
        question = check_question(snap.suggested_question, agent.vocab)
        truth = session.ground_truth(question, snap)
        assert truth is not None, snap.suggested_question
        right = agent.vocab.answers.index(truth)
        kept = session.history.steps()

        def job(room):
            att = attribution_view.attribute(agent, room, kept, snap.step, question.ids, session.probe)
            report = attribution_view.describe(att, agent.vocab.answers, truth)
            steps, before = attribution_view.window(kept, snap.step)
            frames = attribution_view.kept_frames(room, steps)
            n = len(steps)
            attributed = np.argsort([s["delta_truth"] for s in report["steps"]])[:BLANKED]
            masks = [np.isin(np.arange(n), attributed)]
            masks += [np.isin(np.arange(n), rng.choice(n, BLANKED, replace=False)) for _ in range(RANDOM_DRAWS)]
            final = attribution_view.rerun_blanked(agent, frames, steps, before, np.stack(masks))
            p = agent.answer_probabilities_of_states(final, question.ids, session.probe).numpy()[:, right]
            return report["p_truth"] - p[0], float(np.mean(report["p_truth"] - p[1:]))

        return worker.run(agent.env_config, job)
    finally:
        manager.close(session.id)


def test_blanking_the_most_attributed_frames_lowers_the_right_answer_more_than_random_ones():
    agent = checkpoint_agent(CHECKPOINT)
    manager = SessionManager(agent, ServerSettings(start_playing=False, auto_next=False, seed=0))
    worker = RoomWorker()
    rng = np.random.default_rng(0)
    try:
        drops = np.array([drops_in_room(agent, manager, worker, seed, rng) for seed in ROOMS])  # [rooms, 2]
    finally:
        worker.close()
        manager.shutdown()
    attributed, random = drops[:, 0], drops[:, 1]
    assert attributed.mean() > random.mean(), drops
