#!/usr/bin/env bash
# The reader square: each agent's episodes (the same rooms, actions and frames) read by the other agent's network
# and by an untrained network, post hoc with score.sh's probe (probe.sh) and the committed rows' budget. Skips
# result files already written.
#   bash lab/experiments/cpu_distinct/readers.sh STEM=RUN STEM=RUN    e.g. simcore_3m_s2=runs/simcore_cpu_distinct_s2 \
#                                                                        lstm_3m_s2=runs/lstm_cpu_distinct_s2
# Writes posthoc_READER_reads_STEM.json here (READER: the other STEM, or "untrained"); each agent reading its own
# episodes is score.sh's posthoc_STEM.json. The untrained network is runs/untrained_simcore_cpu_distinct (made with
# --frames 0 if missing: SimCore's initial weights, seed 0).
set -euo pipefail
cd "$(dirname "$0")/../../.."
R=docs/results/cpu_distinct U=runs/untrained_simcore_cpu_distinct
TRAIN_ROOMS=2000 TEST_ROOMS=300 UPDATES=6000
export MUJOCO_GL=${MUJOCO_GL:-egl}
source lab/experiments/cpu_distinct/probe.sh
(( $# == 2 )) || { echo "usage: readers.sh STEM=RUN STEM=RUN" >&2; exit 2; }
declare -A RUN=([untrained]=$U)
stems=()
for pair in "$@"; do stem=${pair%%=*}; RUN[$stem]=${pair#*=}; stems+=("$stem"); done
[[ -d $U/checkpoints ]] || python -m agents.train --agent simcore --preset cpu_distinct --seed 0 --out "$U" --frames 0 >/dev/null
for own in "${stems[@]}"; do
  for reader in "${stems[@]}" untrained; do
    [[ $reader == "$own" ]] && continue
    out=$R/posthoc_${reader}_reads_${own}.json
    if [[ -s $out ]]; then echo "$out: written already"; continue; fi
    echo "$reader reads $own: $(date -u +%H:%M)"
    posthoc_probe "${RUN[$own]}" --reader "${RUN[$reader]}" > "$out.part"
    mv "$out.part" "$out"
  done
done
