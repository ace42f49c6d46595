"""Train against held-out accuracy of a supervised run (its result.json, model and probe).

MUJOCO_GL=egl PYTHONPATH=. python docs/results/supervised_binding/trainacc.py RUN_DIR ROOMS
"""

import json
import sys

import numpy as np
import safetensors.torch
import torch

from agents.diagnostics.episodes import collect_episodes
from agents.diagnostics.supervised import SUPERVISED_BLOCK, SupervisedConfig, build_model, build_probe, state_set
from agents.probing.evaluate import eval_seeds
from agents.probing.posthoc import build_questions, score
from env.questions import LEVELS, QuestionConfig

torch.set_num_threads(1)
run_dir = sys.argv[1]
n = int(sys.argv[2])
r = json.load(open(run_dir + "/result.json"))
cfg = SupervisedConfig(**{k: v for k, v in r["config"].items()})
model, env_cfg = build_model(cfg)
model.load_state_dict(safetensors.torch.load_file(run_dir + "/model.safetensors"))
qcfg = QuestionConfig.for_env(env_cfg)
probe = build_probe(model, qcfg, cfg)
probe.load_state_dict(safetensors.torch.load_file(run_dir + "/probe.safetensors"))
model.eval()
probe.eval()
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
