"""Fast memory experiments: frozen pretrained encoder, embeddings precomputed; core + probe trained densely."""

import argparse
import json
import pickle
import time

import numpy as np
import torch

from agents.probe import train_qa
from agents.probing.posthoc import build_questions
from env.questions import LEVELS, QuestionConfig
from lab.diagnostics.encoder_pretrain import encoder_parameters, pretrain_encoder
from lab.diagnostics.supervised import (
    PairIndex,
    SupervisedConfig,
    build_model,
    build_probe,
    curve_point,
    dense_batch,
    embed_episodes,
)

torch.set_num_threads(1)
p = argparse.ArgumentParser()
p.add_argument("--updates", type=int, default=300)
p.add_argument("--rooms", type=int, default=1000)
p.add_argument("--set", nargs="*", default=[])
p.add_argument("--eval-every", type=int, default=100)
p.add_argument("--tag", default="x")
p.add_argument("--joint", action="store_true")
a = p.parse_args()
over = {}
for kv in a.set:
    k, v = kv.split("=")
    over[k] = json.loads(v)
cfg = SupervisedConfig(
    env_preset="distinct_small",
    train_preset="cpu_distinct",
    dense=True,
    asks_per_question=8,
    encoder_pretrain_updates=500,
    freeze_encoder=True,
    train_episodes=a.rooms,
    test_episodes=300,
    seed=0,
    **over,
)
C = "runs/review_shape/cache/"  # made by lab/experiments/supervised_shape_review/staged.py
train = pickle.load(open(C + "train_2000.pkl", "rb"))
test = pickle.load(open(C + "test_300.pkl", "rb"))
train = train.first(a.rooms) if hasattr(train, "first") else train
model, env_cfg = build_model(cfg)
t0 = time.time()
enc_path = C + ("pre500_joint_encoder.pt" if a.joint else "pre500_encoder.pt")
try:
    sd = torch.load(enc_path)
    model.agent.load_state_dict(sd, strict=False)
    print("loaded encoder")
except FileNotFoundError:
    print(pretrain_encoder(model.agent, env_cfg, train, test, 500, seed=0, joint=a.joint))
    torch.save(
        {k: v for k, v in model.agent.state_dict().items() if k.startswith(("encoder", "embedding_norm"))}, enc_path
    )
for q in encoder_parameters(model.agent):
    q.requires_grad_(False)


train_e, test_e = embed_episodes(model, train), embed_episodes(model, test)  # as the tool does
print("embedded", time.time() - t0, flush=True)
qcfg = QuestionConfig.for_env(env_cfg)
rng = np.random.default_rng([cfg.seed, 0])
steps = env_cfg.episode_steps
train_q = build_questions(train.objects, qcfg, LEVELS, rng, seen_step=train.seen_step, never=steps)
test_q = build_questions(
    test.objects, qcfg, LEVELS, np.random.default_rng([cfg.seed, 1]), seen_step=test.seen_step, never=steps
)
pairs = PairIndex(train_q, a.rooms)
probe = build_probe(model, qcfg, cfg)
agent_lr = cfg.learning_rate if cfg.agent_learning_rate is None else cfg.agent_learning_rate
opt = torch.optim.Adam(
    [
        {"params": [q for q in model.parameters() if q.requires_grad], "lr": agent_lr},
        {"params": list(probe.parameters())},
    ],
    lr=cfg.learning_rate,
)
model.train()


def next_batch():
    rooms = np.sort(rng.choice(a.rooms, cfg.rooms_per_update, replace=False))
    return dense_batch(model, train_e, pairs, rooms, cfg, rng)


curve = []


def evaluate(u):
    pt = curve_point(model, probe, test_e, test_q, env_cfg, 300, False)
    tr = curve_point(model, probe, train_e, train_q, env_cfg, 300, False)
    row = {
        "u": u,
        "t": round(time.time() - t0),
        **{k: round(pt[k], 3) for k in ("color", "shape", "near_color", "existence_shape", "mean")},
        "train_color": round(tr["color"], 3),
        "train_shape": round(tr["shape"], 3),
    }
    print(json.dumps(row), flush=True)
    curve.append(row)
    return pt


train_qa(probe, next_batch, opt, a.updates, clip_norm=40.0, eval_every=a.eval_every, evaluate=evaluate)
json.dump(
    {"tag": a.tag, "set": over, "rooms": a.rooms, "curve": curve},
    open(f"docs/results/supervised_binding/mem_{a.tag}.json", "w"),
)
