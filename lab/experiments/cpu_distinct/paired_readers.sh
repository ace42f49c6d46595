#!/usr/bin/env bash
# Issue 31's step-1 score of a served agent: the agent, the untrained network of its architecture and another agent's
# network read the same episodes (the agent's), one probe each on the same batches from a pool of fresh rooms
# (--stream), paired differences from a bootstrap over rooms (`agents.probe run --readers`, docs/probing.md).
#   bash lab/experiments/cpu_distinct/paired_readers.sh [CHECKPOINT] [OTHER[,OTHER...]]
#       default: checkpoints/simcore_cpu_distinct, other checkpoints/lstm_cpu_distinct
#   ROOMS=4000 (training pool), TEST=500 (held-out rooms), UPDATES=1500 (per probe)
#   PRESET=cpu_distinct_objects   the agent's training preset: results in docs/results/PRESET/ (default cpu_distinct)
#   NAME=simcore_3m_s0            the report's name (default: the name of CHECKPOINT's folder)
# Writes docs/results/PRESET/readers_NAME.json (the whole JSON report) and a .log beside it, and keeps the agent's
# probe in runs/probes/NAME_stream (for `agents.export --probe`: the app's probe trained by step 1).
set -euo pipefail
cd "$(dirname "$0")/../../.."
C=${1:-checkpoints/simcore_cpu_distinct} OTHER=${2:-checkpoints/lstm_cpu_distinct}
ROOMS=${ROOMS:-4000} TEST=${TEST:-500} UPDATES=${UPDATES:-1500}
export MUJOCO_GL=${MUJOCO_GL:-egl} OMP_NUM_THREADS=1
R=docs/results/${PRESET:-cpu_distinct}
mkdir -p "$R"
name=${NAME:-$(basename "$C")}
out=$R/readers_$name.json
python -m agents.probe run --checkpoint "$C" --readers "untrained,$OTHER" --stream --train-episodes "$ROOMS" \
  --test-episodes "$TEST" --updates "$UPDATES" --control none --no-compositional --threads 1 --json --out "runs/probes/${name}_stream" \
  > "$out.part" 2> "${out%.json}.log"
mv "$out.part" "$out"
echo "wrote $out"
