#!/usr/bin/env bash
# Issue 31 step 3, perception first: agents trained with RL in the cpu_distinct_perceiving preset (every kind starts
# from the same encoder, taught colour and shape by privileged labels and frozen: docs/notes/2026-12-25-perception-first.md),
# then scored by step 1's paired readers on their own episodes: the agent, the untrained network (the run's initial
# weights: that encoder and a core at its seed's initial weights) and READERS (default: the end-to-end objects-preset
# SimCore, the same head with an encoder that learnt), one probe each on the same batches of fresh rooms.
#   bash lab/experiments/perception_first/rl.sh KIND:SEED [KIND:SEED ...]     e.g. simcore:0 lstm:0
#   FRAMES=3000000 bash lab/experiments/perception_first/rl.sh simcore:0     trained on (resumed) to 3M frames
# Each run into runs/KIND_cpu_distinct_perceiving_sSEED (resumed from its last checkpoint if it has one), its metrics
# copied to docs/results/cpu_distinct_perceiving/NAME.metrics.jsonl, an export in runs/exports/NAME_perceiving, the
# readers' report in docs/results/cpu_distinct_perceiving/readers_NAME.json (NAME: KIND_sSEED at 1M frames,
# KIND_<F>m_sSEED at F million); a run whose report exists is skipped.  Training takes both cores; the readers one.
set -euo pipefail
cd "$(dirname "$0")/../../.."
PRESET=cpu_distinct_perceiving
R=docs/results/$PRESET
mkdir -p "$R"
FRAMES=${FRAMES:-1000000}
READERS=${READERS:-checkpoints/pending/simcore_cpu_distinct_objects_s0}
export MUJOCO_GL=${MUJOCO_GL:-egl}
if [[ $FRAMES == 1000000 ]]; then tag=""
elif (( FRAMES % 1000000 == 0 )); then tag="$((FRAMES / 1000000))m_"
else echo "FRAMES must be a whole number of millions, got $FRAMES" >&2; exit 2; fi
for spec in "$@"; do
  kind=${spec%%:*} seed=${spec#*:}
  name=${kind}_${tag}s${seed} run=runs/${kind}_${PRESET}_s${seed}
  [[ -s $R/readers_$name.json ]] && { echo "$name: scored already ($R/readers_$name.json)"; continue; }
  resume=()
  [[ -d $run/checkpoints ]] && resume=(--resume)
  echo "$name: training $(date -u +%H:%M)"
  python -m agents.train --agent "$kind" --preset "$PRESET" --seed "$seed" --out "$run" --frames "$FRAMES" "${resume[@]}"
  cp "$run/metrics.jsonl" "$R/$name.metrics.jsonl"
  python -m agents.export "$run" --out "runs/exports/${name}_perceiving" --force
  echo "$name: readers $(date -u +%H:%M)"
  PRESET=$PRESET NAME=$name bash lab/experiments/cpu_distinct/paired_readers.sh "runs/exports/${name}_perceiving" "$READERS"
  echo "$name: done $(date -u +%H:%M)"
done
