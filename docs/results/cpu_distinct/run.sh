#!/usr/bin/env bash
# Trains and scores cpu_distinct runs, one after another, skipping those whose results are already committed:
#   bash docs/results/cpu_distinct/run.sh KIND:SEED [KIND:SEED ...]     e.g. simcore:2 lstm:2 nosg:0 question_only:0
# Each run: agents.train --preset cpu_distinct --frames 1000000 into runs/KIND_cpu_distinct_sSEED (resumed from its
# last checkpoint if the folder has one), its metrics copied to KIND_sSEED.metrics.jsonl here, then score.sh with
# the budget of the committed rows. A session that stops mid-run loses only what runs/ held on that machine.
set -euo pipefail
cd "$(dirname "$0")/../../.."
R=docs/results/cpu_distinct
export MUJOCO_GL=${MUJOCO_GL:-egl}
for spec in "$@"; do
  kind=${spec%%:*} seed=${spec#*:}
  name=${kind}_s${seed} run=runs/${kind}_cpu_distinct_s${seed}
  if [[ -s $R/eval_online_$name.json ]]; then echo "$name: scored already ($R/eval_online_$name.json)"; continue; fi
  resume=()
  [[ -d $run/checkpoints ]] && resume=(--resume)
  echo "$name: training $(date -u +%H:%M)"
  python -m agents.train --agent "$kind" --preset cpu_distinct --seed "$seed" --out "$run" --frames 1000000 "${resume[@]}"
  cp "$run/metrics.jsonl" "$R/$name.metrics.jsonl"
  echo "$name: scoring $(date -u +%H:%M)"
  TRAIN_ROOMS=2000 UPDATES=6000 EPISODES=150 bash $R/score.sh "$run" "$name"
  echo "$name: done $(date -u +%H:%M)"
done
