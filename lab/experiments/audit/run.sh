#!/usr/bin/env bash
# Audits the served agent's probes on held-out rooms played as a session plays them (issue 33), refits their
# temperatures over each level's own answers on the audit's kept logits, and rebuilds docs/results/audit/README.md.
#   bash lab/experiments/audit/run.sh [KIND]        default: simcore (checkpoints/KIND_cpu_distinct)
# Budget: EPISODES per level (default 2000) or MINUTES (default 58), whichever ends first, at nice 10 on one thread;
# the committed audit: 1,760 rooms per level in 58 minutes on a shared 2-core machine (load 4 to 8).
set -euo pipefail
cd "$(dirname "$0")/../../.."
export MUJOCO_GL=${MUJOCO_GL:-egl}
KIND=${1:-simcore} EPISODES=${EPISODES:-2000} MINUTES=${MINUTES:-58}
C=checkpoints/${KIND}_cpu_distinct
mkdir -p runs/audit
nice -n 10 python -m app.audit --checkpoint "$C" --episodes "$EPISODES" --minutes "$MINUTES" --batch-size 16 \
  --top 40 --out "$C/audit.json" --save-logits "runs/audit/$KIND.npz"
nice -n 10 python -m app.recalibrate --checkpoint "$C" --logits "runs/audit/$KIND.npz" --write
python lab/experiments/audit/table.py
