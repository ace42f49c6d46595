#!/usr/bin/env bash
# Scores one cpu_distinct run as Table 2 does: a post-hoc probe on the frozen agent (held-out rooms, the seen-object
# protocol), that probe exported with the agent for serving (posthoc/), and agents.evaluate on the export (its own
# seeds) with each probe.
#   bash lab/experiments/cpu_distinct/score.sh RUN NAME    e.g. runs/simcore_cpu_distinct_s0 simcore_s0
# Writes docs/results/cpu_distinct/{posthoc,eval,eval_online}_NAME.json and the serving folder runs/served/NAME.
# TRAIN_ROOMS, TEST_ROOMS, UPDATES and EPISODES override the budget (defaults below).
set -euo pipefail
cd "$(dirname "$0")/../../.."
RUN=$1 NAME=$2 R=docs/results/${PRESET:-cpu_distinct}  # PRESET: the run's training preset (run.sh)
TRAIN_ROOMS=${TRAIN_ROOMS:-3000} TEST_ROOMS=${TEST_ROOMS:-300} UPDATES=${UPDATES:-8000} EPISODES=${EPISODES:-200}
export MUJOCO_GL=${MUJOCO_GL:-egl}
mkdir -p runs/probes runs/served
source lab/experiments/cpu_distinct/probe.sh
posthoc_probe "$RUN" --out "runs/probes/$NAME" > "$R/posthoc_$NAME.json"
python -m agents.export "$RUN" --out "runs/served/$NAME" --probe "runs/probes/$NAME" --force
python -m agents.evaluate --checkpoint "runs/served/$NAME" --probe posthoc --episodes "$EPISODES" --seed 1 --threads 1 --json \
  > "$R/eval_$NAME.json"
python -m agents.evaluate --checkpoint "runs/served/$NAME" --probe online --episodes "$EPISODES" --seed 1 --threads 1 --json \
  > "$R/eval_online_$NAME.json"
# each evaluation beside its probe: eval.json (online), posthoc/eval.json (post hoc)
python -m agents.export "$RUN" --out "runs/served/$NAME" --probe "runs/probes/$NAME" --eval "$R/eval_$NAME.json" \
  --eval "$R/eval_online_$NAME.json" --force
