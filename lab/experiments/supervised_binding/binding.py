"""Which wrong colour/shape answers of a supervised run name another object of the room (binding errors), on the
300 cached held-out rooms: :func:`lab.diagnostics.supervised.binding_errors`, as the tool's own report.

PYTHONPATH=. python lab/experiments/supervised_binding/binding.py RUN_DIR
"""

import pickle
import sys

import numpy as np
import torch
from _run import load_run

from agents.probing.posthoc import build_questions
from env.questions import LEVELS
from env.questions.vocab import vocabulary
from lab.diagnostics.supervised import binding_errors, state_set

torch.set_num_threads(1)
cfg, model, probe, env_cfg, qcfg = load_run(sys.argv[1])
test = pickle.load(open("runs/review_shape/cache/test_300.pkl", "rb"))
q = build_questions(test.objects, qcfg, LEVELS, np.random.default_rng([0, 1]), seen_step=test.seen_step, never=50)
st = state_set(model, test, env_cfg, False)
for level, b in binding_errors(probe, st, q, test.objects, vocabulary(qcfg.count_values).entries).items():
    print(
        level,
        "n",
        b["n"],
        "acc",
        round(b["accuracy"], 3),
        "wrong: another object of the room",
        b["another_object"],
        "absent from room",
        b["wrong"] - b["another_object"],
        "E[1/k]",
        round(b["guess_among_room"], 3),
    )
