#!/usr/bin/env bash
# Trains and scores cpu_distinct runs, one after another, skipping those whose results are already committed:
#   bash lab/experiments/cpu_distinct/run.sh KIND:SEED [KIND:SEED ...]     e.g. simcore:2 lstm:2 nosg:0 question_only:0
#   FRAMES=3000000 bash lab/experiments/cpu_distinct/run.sh simcore:2       the same run trained on to 3M frames
# Each run: agents.train --preset cpu_distinct --frames FRAMES (default 1M) into runs/KIND_cpu_distinct_sSEED (resumed
# from its last checkpoint if the folder has one, so a run scored at 1M goes on from there), its metrics copied to
# NAME.metrics.jsonl here, then score.sh with the budget of the committed rows. NAME is KIND_sSEED at 1M frames and
# KIND_<F>m_sSEED at F million (FRAMES a whole number of millions). A session that stops mid-run loses only what
# runs/ held on that machine.
#   PRESET=cpu_distinct_memory bash lab/experiments/cpu_distinct/run.sh simcore:0   another training preset in the same
# room (issue 31 step 3): runs/KIND_PRESET_sSEED, results in docs/results/PRESET/.
set -euo pipefail
cd "$(dirname "$0")/../../.."
PRESET=${PRESET:-cpu_distinct}
R=docs/results/$PRESET
mkdir -p "$R"
FRAMES=${FRAMES:-1000000}
export MUJOCO_GL=${MUJOCO_GL:-egl}
if [[ $FRAMES == 1000000 ]]; then tag=""
elif (( FRAMES % 1000000 == 0 )); then tag="$((FRAMES / 1000000))m_"
else echo "FRAMES must be a whole number of millions, got $FRAMES" >&2; exit 2; fi
for spec in "$@"; do
  kind=${spec%%:*} seed=${spec#*:}
  name=${kind}_${tag}s${seed} run=runs/${kind}_${PRESET}_s${seed}
  if [[ -s $R/eval_online_$name.json ]]; then echo "$name: scored already ($R/eval_online_$name.json)"; continue; fi
  resume=()
  [[ -d $run/checkpoints ]] && resume=(--resume)
  echo "$name: training $(date -u +%H:%M)"
  python -m agents.train --agent "$kind" --preset "$PRESET" --seed "$seed" --out "$run" --frames "$FRAMES" "${resume[@]}"
  cp "$run/metrics.jsonl" "$R/$name.metrics.jsonl"
  echo "$name: scoring $(date -u +%H:%M)"
  TRAIN_ROOMS=2000 UPDATES=6000 EPISODES=150 PRESET=$PRESET bash lab/experiments/cpu_distinct/score.sh "$run" "$name"
  echo "$name: done $(date -u +%H:%M)"
done
