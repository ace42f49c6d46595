"""Perfect perception, real episodes: frame embeddings synthesised from the segmentation counts, core + probe trained
densely as in the supervised tool.  --code additive (colour part + shape part) or joint (one code per pair)."""

import argparse
import dataclasses
import json
import pickle
import time

import numpy as np
import torch

from agents.probe import train_qa
from agents.probing.posthoc import build_questions
from env.catalog import COLORS
from env.questions import LEVELS, QuestionConfig
from lab.diagnostics.supervised import (
    PairIndex,
    SupervisedConfig,
    build_model,
    build_probe,
    curve_point,
    dense_batch,
)

torch.set_num_threads(1)
p = argparse.ArgumentParser()
p.add_argument("--updates", type=int, default=300)
p.add_argument("--rooms", type=int, default=1000)
p.add_argument("--code", default="additive")
p.add_argument("--tag", default="s")
p.add_argument("--eval-every", type=int, default=100)
a = p.parse_args()
cfg = SupervisedConfig(
    env_preset="distinct_small",
    train_preset="cpu_distinct",
    dense=True,
    asks_per_question=8,
    train_episodes=a.rooms,
    test_episodes=300,
    seed=0,
)
C = "runs/review_shape/cache/"  # made by lab/experiments/supervised_shape_review/staged.py
train = pickle.load(open(C + "train_2000.pkl", "rb")).first(a.rooms)
test = pickle.load(open(C + "test_300.pkl", "rb"))
model, env_cfg = build_model(cfg)
E = model.agent.cfg.embedding_size
g = np.random.default_rng(0)
shapes = list(env_cfg.shape_kinds)
U_c, U_s = g.standard_normal((len(COLORS), E)), g.standard_normal((len(shapes), E))
U_cs = g.standard_normal((len(COLORS), len(shapes), E))
wall = g.standard_normal(E)


def synth(eps):
    N, T = eps.frames.shape[:2]
    z = np.tile(wall, (N, T, 1)) + 0.3 * g.standard_normal((N, T, E))
    for n, room in enumerate(eps.objects):
        for k, o in enumerate(room):
            ci, si = COLORS.index(o.color), shapes.index(o.shape)
            code = U_cs[ci, si] if a.code == "joint" else U_c[ci] + U_s[si]
            vis = eps.pixels[n, :, k] >= 50
            z[n, vis] += 2.0 * code
    z = (z - z.mean(-1, keepdims=True)) / z.std(-1, keepdims=True)  # a LayerNorm, as the agent's
    return dataclasses.replace(eps, frames=z.astype(np.float32))


train_e, test_e = synth(train), synth(test)
model.embedded = True
qcfg = QuestionConfig.for_env(env_cfg)
rng = np.random.default_rng([0, 0])
train_q = build_questions(train.objects, qcfg, LEVELS, rng, seen_step=train.seen_step, never=50)
test_q = build_questions(test.objects, qcfg, LEVELS, np.random.default_rng([0, 1]), seen_step=test.seen_step, never=50)
pairs = PairIndex(train_q, a.rooms)
probe = build_probe(model, qcfg, cfg)
params = [q for n, q in model.named_parameters() if not n.startswith(("agent.encoder", "agent.embedding_norm"))]
opt = torch.optim.Adam([{"params": params}, {"params": list(probe.parameters())}], lr=1e-3)
t0 = time.time()
curve = []


def next_batch():
    rooms = np.sort(rng.choice(a.rooms, 16, replace=False))
    return dense_batch(model, train_e, pairs, rooms, cfg, rng)


def evaluate(u):
    pt = curve_point(model, probe, test_e, test_q, env_cfg, 300, False)
    row = {
        "u": u,
        "t": round(time.time() - t0),
        **{k: round(pt[k], 3) for k in ("color", "shape", "near_color", "existence_shape", "count_color", "mean")},
    }
    print(json.dumps(row), flush=True)
    curve.append(row)
    return pt


train_qa(probe, next_batch, opt, a.updates, clip_norm=40.0, eval_every=a.eval_every, evaluate=evaluate)
json.dump({"code": a.code, "curve": curve}, open(f"docs/results/supervised_binding/synth_{a.tag}.json", "w"))
