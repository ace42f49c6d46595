"""The staged experiments of docs/notes/2026-12-16-supervised-shape-review.md: where the end-to-end QA path loses shape.

The full ``cpu_distinct`` network and a QA probe without stop-gradient, trained on the colour and shape questions of
``distinct_small`` explorer episodes only, each question asked at one of three steps:

* ``largest``: the step at which its object had the most visible pixels (no memory needed: perception and readout);
* ``dense``: a random step at or after the one it was first seen at (``lab.diagnostics.supervised --dense``);
* ``final``: the episode's last step.

Every check scores all three on held-out rooms, and a linear read (a logistic regression on the frozen frame
embedding) of the most visible object's colour and shape: what the encoder itself holds.

    MUJOCO_GL=egl PYTHONPATH=. python lab/experiments/supervised_shape_review/staged.py --ask largest --updates 300 \\
        --out docs/results/supervised_shape_review/largest.jsonl

``--encoder-pretrain-updates`` first trains the encoder on the frames' most visible object
(:mod:`lab.diagnostics.encoder_pretrain`) and ``--freeze-encoder`` keeps it fixed after.  Episodes are collected
once into ``--cache`` (2,000 training and 300 held-out rooms of the supervised tool's seeds: ~8 minutes on one core).
"""

from __future__ import annotations

import argparse
import json
import pickle
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from agents.probe import qa_loss
from agents.probing.evaluate import eval_seeds
from env.config import PRESETS as ENV_PRESETS
from env.questions import QuestionConfig
from env.questions.seen import SEEN_PIXELS
from env.questions.templates import render
from env.questions.vocab import vocabulary
from lab.diagnostics.encoder_pretrain import encoder_parameters, largest_object_labels, pretrain_encoder
from lab.diagnostics.episodes import Episodes, collect_episodes, time_major
from lab.diagnostics.supervised import SUPERVISED_BLOCK, SupervisedConfig, build_model, build_probe

ROOM = ENV_PRESETS["distinct_small"]
MODES = ("largest", "dense", "final")


def episodes(cache: Path, name: str, block: int, n: int) -> Episodes:
    """``n`` explorer episodes of the seed block, collected once and kept in ``cache``."""
    path = cache / f"{name}_{n}.pkl"
    if not path.is_file():
        cache.mkdir(parents=True, exist_ok=True)
        path.write_bytes(pickle.dumps(collect_episodes(ROOM, eval_seeds(0, block, n), 0, name, visibility=True)))
    return pickle.loads(path.read_bytes())


def questions(eps: Episodes, vocab) -> list[tuple]:
    """Every colour and shape question of each room about an object seen (>= SEEN_PIXELS in a frame):
    ``(room, level, tokens, answer id, first seen step, most visible step)``."""
    rows = []
    for r, objects in enumerate(eps.objects):
        for level in ("color", "shape"):
            for i, o in enumerate(objects):
                key, answer = (o.shape, o.color) if level == "color" else (o.color, o.shape)
                named = [(q.shape if level == "color" else q.color) == key for q in objects]
                seen = np.nonzero(eps.pixels[r, :, i] >= SEEN_PIXELS)[0]
                if sum(named) != 1 or len(seen) == 0:
                    continue
                tokens = vocab.encode(render(level, (key,)))
                rows.append(
                    (r, level, tokens, vocab.answer_id(answer), int(seen[0]), int(eps.pixels[r, :, i].argmax()))
                )
    return rows


def ask_steps(qs: list[tuple], mode: str, steps: int, rng: np.random.Generator) -> torch.Tensor:
    seen, largest = np.array([q[4] for q in qs]), np.array([q[5] for q in qs])
    if mode == "final":
        return torch.full((len(qs),), steps - 1)
    if mode == "largest":
        return torch.from_numpy(largest)
    return torch.from_numpy(seen + (rng.random(len(qs)) * (steps - seen)).astype(np.int64))


def answer_logits(model, probe, eps: Episodes, qs: list[tuple], rooms: np.ndarray, mode: str, rng) -> torch.Tensor:
    """The probe's logits for questions ``qs`` about ``rooms`` (sorted), each read at its ``mode`` step."""
    out = model.agent(*time_major(eps, rooms)[:4])
    position = torch.from_numpy(np.searchsorted(rooms, [q[0] for q in qs]))
    ask = ask_steps(qs, mode, eps.frames.shape[1], rng)
    h = out.states.h[ask, :, position].transpose(0, 1)  # [layers, n, hidden]
    c = out.states.c[ask, :, position].transpose(0, 1)
    return probe((h, c), torch.from_numpy(np.stack([q[2] for q in qs])))


@torch.no_grad()
def evaluate(model, probe, eps: Episodes, qs: list[tuple], rooms: int = 150) -> dict[str, float]:
    model.eval()
    result = {}
    for mode in MODES:
        rng, hits = np.random.default_rng(123), {"color": [], "shape": []}
        for chunk in np.array_split(np.arange(rooms), rooms // 30):
            sub = [q for q in qs if chunk[0] <= q[0] <= chunk[-1]]
            logits = answer_logits(model, probe, eps, sub, chunk, mode, rng)
            for q, guess in zip(sub, logits.argmax(-1).tolist(), strict=True):
                hits[q[1]].append(guess == q[3])
        result |= {f"{mode}/{lv}": round(float(np.mean(h)), 3) for lv, h in hits.items()}
    model.train()
    return result


def linear_read(agent, train: Episodes, test: Episodes) -> dict[str, float]:
    """A logistic regression of the most visible object's colour and shape on the frozen frame embedding."""

    def embed(eps: Episodes, n: int) -> tuple[torch.Tensor, ...]:
        episode, step, colour, shape = (a[:n] for a in largest_object_labels(eps, ROOM))
        with torch.no_grad():
            z = torch.cat(
                [
                    agent.embedding_norm(
                        agent.frame_features(torch.from_numpy(eps.frames[episode[i : i + 1000], step[i : i + 1000]]))
                    )
                    for i in range(0, len(episode), 1000)
                ]
            )
        return z, torch.from_numpy(colour), torch.from_numpy(shape)

    (z_train, *y_train), (z_test, *y_test) = embed(train, 8000), embed(test, 4000)
    mean, std = z_train.mean(0), z_train.std(0) + 1e-6
    result = {}
    for k, name in enumerate(("color", "shape")):
        torch.manual_seed(0)
        read = nn.Linear(z_train.shape[1], int(y_train[k].max()) + 1)
        opt = torch.optim.Adam(read.parameters(), lr=1e-2)
        for _ in range(300):
            loss = F.cross_entropy(read((z_train - mean) / std), y_train[k]) + 1e-4 * read.weight.pow(2).sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            result[f"linear/{name}"] = round(
                float((read((z_test - mean) / std).argmax(-1) == y_test[k]).float().mean()), 3
            )
    return result


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ask", default="dense", choices=MODES)
    p.add_argument("--asks", type=int, default=1, help="steps each question is asked at per update (dense)")
    p.add_argument("--updates", type=int, default=300)
    p.add_argument("--eval-every", type=int, default=100)
    p.add_argument("--rooms", type=int, default=16, help="rooms unrolled per update")
    p.add_argument("--lr-encoder", type=float, default=1e-4)
    p.add_argument("--lr-core", type=float, default=1e-4)
    p.add_argument("--lr-probe", type=float, default=1e-3)
    p.add_argument("--encoder-pretrain-updates", type=int, default=0)
    p.add_argument("--freeze-encoder", action="store_true")
    p.add_argument("--cache", default="runs/review_shape/cache")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    vocab = vocabulary(QuestionConfig.for_env(ROOM).count_values)
    train = episodes(Path(args.cache), "train", SUPERVISED_BLOCK, 2000)
    test = episodes(Path(args.cache), "test", SUPERVISED_BLOCK + 1, 300)
    train_q, test_q = questions(train, vocab), questions(test, vocab)
    by_room: dict[int, list[int]] = {}
    for k, q in enumerate(train_q):
        by_room.setdefault(q[0], []).append(k)
    cfg = SupervisedConfig(env_preset="distinct_small", train_preset="cpu_distinct")
    model, _ = build_model(cfg)
    probe = build_probe(model, QuestionConfig.for_env(ROOM), cfg)
    agent = model.agent
    rows: list[dict] = [{"config": vars(args), "linear_at_init": linear_read(agent, train, test)}]
    if args.encoder_pretrain_updates:
        rows[0]["encoder_pretrain"] = pretrain_encoder(agent, ROOM, train, test, args.encoder_pretrain_updates)
    encoder = encoder_parameters(agent)
    for param in encoder if args.freeze_encoder else []:
        param.requires_grad_(False)
    groups = [{"params": list(agent.core.parameters()), "lr": args.lr_core}]
    groups += [{"params": list(probe.parameters()), "lr": args.lr_probe}]
    groups += [] if args.freeze_encoder else [{"params": encoder, "lr": args.lr_encoder}]
    opt = torch.optim.Adam(groups)
    rng, start, losses = np.random.default_rng(0), time.perf_counter(), []
    print(json.dumps(rows[0]), flush=True)
    for update in range(1, args.updates + 1):
        rooms = np.sort(rng.choice(sorted(by_room), args.rooms, replace=False))
        qs = [train_q[k] for r in rooms for k in by_room[r]] * args.asks
        loss = qa_loss(answer_logits(model, probe, train, qs, rooms, args.ask, rng), torch.tensor([q[3] for q in qs]))
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_([q for g in groups for q in g["params"]], 40.0)
        opt.step()
        losses.append(float(loss.detach()))
        if update % args.eval_every == 0:
            row = {"update": update, "loss": round(float(np.mean(losses[-args.eval_every :])), 3)}
            row |= evaluate(model, probe, test, test_q) | linear_read(agent, train, test)
            row["minutes"] = round((time.perf_counter() - start) / 60, 1)
            rows.append(row)
            print(json.dumps(row), flush=True)
    if args.out:
        Path(args.out).write_text("".join(json.dumps(r) + "\n" for r in rows))


if __name__ == "__main__":
    main()
