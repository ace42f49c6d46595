"""Train against held-out accuracy of a supervised run (its result.json, model and probe).

MUJOCO_GL=egl PYTHONPATH=. python lab/experiments/supervised_binding/trainacc.py RUN_DIR ROOMS
"""

import sys

import numpy as np
import torch
from _run import load_run

from agents.probing.evaluate import eval_seeds
from agents.probing.posthoc import build_questions, score
from env.questions import LEVELS
from lab.diagnostics.episodes import collect_episodes
from lab.diagnostics.supervised import SUPERVISED_BLOCK, state_set

torch.set_num_threads(1)
cfg, model, probe, env_cfg, qcfg = load_run(sys.argv[1])
n = int(sys.argv[2])
for name, block in (("train", SUPERVISED_BLOCK), ("test", SUPERVISED_BLOCK + 1)):
    eps = collect_episodes(env_cfg, eval_seeds(cfg.seed, block, n), cfg.seed, name, visibility=True)
    q = build_questions(
        eps.objects,
        qcfg,
        LEVELS,
        np.random.default_rng([cfg.seed, 0 if name == "train" else 1]),
        seen_step=eps.seen_step,
        never=env_cfg.episode_steps,
    )
    st = state_set(model, eps, env_cfg, False)
    out = {}
    for lv in ("color", "shape", "near_color", "existence_shape"):
        keep = torch.arange(len(q.answers[lv]))
        out[lv] = round(float(np.mean(score(probe, st, q, lv, keep, zero=False))), 3)
    print(name, out, flush=True)
