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
#   READERS=checkpoints/simcore_cpu_distinct,checkpoints/lstm_cpu_distinct PRESET=... bash .../run.sh simcore:0
#       issue 31's step-1 paired readers on the trained run (paired_readers.sh: the agent, the untrained network and
#       these checkpoints read the agent's episodes) into docs/results/PRESET/readers_NAME.json, on one core while
#       score.sh runs on the other (both are single-threaded; an export without a probe, runs/exports/NAME, is what
#       the readers load); a run whose readers file exists is skipped.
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
wants_readers() { [[ -n ${READERS:-} && ! -s $R/readers_$1.json ]]; }  # NAME: READERS set, its report not written
readers() {  # NAME CHECKPOINT: step 1's paired readers on CHECKPOINT, when wanted
  wants_readers "$1" || return 0
  echo "$1: readers $(date -u +%H:%M)"
  PRESET=$PRESET NAME=$1 bash lab/experiments/cpu_distinct/paired_readers.sh "$2" "$READERS"
  echo "$1: readers done $(date -u +%H:%M)"
}
for spec in "$@"; do
  kind=${spec%%:*} seed=${spec#*:}
  name=${kind}_${tag}s${seed} run=runs/${kind}_${PRESET}_s${seed}
  if [[ -s $R/eval_online_$name.json ]]; then
    echo "$name: scored already ($R/eval_online_$name.json)"
    [[ -d runs/served/$name ]] && readers "$name" "runs/served/$name"
    continue
  fi
  resume=()
  [[ -d $run/checkpoints ]] && resume=(--resume)
  echo "$name: training $(date -u +%H:%M)"
  python -m agents.train --agent "$kind" --preset "$PRESET" --seed "$seed" --out "$run" --frames "$FRAMES" "${resume[@]}"
  cp "$run/metrics.jsonl" "$R/$name.metrics.jsonl"
  echo "$name: scoring $(date -u +%H:%M)"
  pid=""
  if wants_readers "$name"; then  # the readers on one core, score.sh on the other
    python -m agents.export "$run" --out "runs/exports/$name" --force
    readers "$name" "runs/exports/$name" &
    pid=$!
  fi
  TRAIN_ROOMS=2000 UPDATES=6000 EPISODES=150 PRESET=$PRESET bash lab/experiments/cpu_distinct/score.sh "$run" "$name"
  [[ -z $pid ]] || wait "$pid"
  echo "$name: done $(date -u +%H:%M)"
done
