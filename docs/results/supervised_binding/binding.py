"""Which wrong colour/shape answers of a supervised run name another object of the room (binding errors).

PYTHONPATH=. python docs/results/supervised_binding/binding.py RUN_DIR
"""

import json
import pickle
import sys

import numpy as np
import safetensors.torch
import torch

from agents.diagnostics.supervised import SupervisedConfig, build_model, build_probe, state_set
from agents.probing.posthoc import _states, build_questions
from env.questions import LEVELS, QuestionConfig
from env.questions.vocab import vocabulary

torch.set_num_threads(1)
run_dir = sys.argv[1]
r = json.load(open(run_dir + "/result.json"))
cfg = SupervisedConfig(**r["config"])
model, env_cfg = build_model(cfg)
model.load_state_dict(safetensors.torch.load_file(run_dir + "/model.safetensors"))
qcfg = QuestionConfig.for_env(env_cfg)
probe = build_probe(model, qcfg, cfg)
probe.load_state_dict(safetensors.torch.load_file(run_dir + "/probe.safetensors"))
model.eval()
probe.eval()
test = pickle.load(open("runs/review_shape/cache/test_300.pkl", "rb"))
q = build_questions(test.objects, qcfg, LEVELS, np.random.default_rng([0, 1]), seen_step=test.seen_step, never=50)
st = state_set(model, test, env_cfg, False)
vocab = vocabulary(qcfg.count_values)
words = vocab.entries
for lv, attr in (("color", "color"), ("shape", "shape")):
    rows = q.room[lv]
    with torch.no_grad():
        pred = probe(_states(st.h, st.c, rows, False), q.tokens[lv]).argmax(-1)
    ans = q.answers[lv]
    right = pred == ans
    other = 0
    absent = 0
    for i in torch.nonzero(~right).squeeze(1).tolist():
        room = test.objects[int(rows[i])]
        w = words[int(pred[i])]
        if any(getattr(o, attr) == w for o in room):
            other += 1
        else:
            absent += 1
    n = len(ans)
    nobj = np.array([len(test.objects[int(x)]) for x in rows])
    print(
        lv,
        "n",
        n,
        "acc",
        round(float(right.float().mean()), 3),
        "wrong: another object of the room",
        other,
        "absent from room",
        absent,
        "mean objects",
        nobj.mean().round(2),
        "E[1/k]",
        (1 / nobj).mean().round(3),
    )
