#!/usr/bin/env bash
# Redraws docs/results/cpu_distinct/{curves,qa_curves}.png from the committed metrics files (nothing is trained).
# Every NAME_sK.metrics.jsonl in the folder (SimCore, CPC|A, LSTM, No-SG, question-only; kinds with no run yet are
# left out) is drawn: one line per run in curves.png, the mean across a kind's seeds (their range shaded) in
# qa_curves.png beside the kind's post-hoc accuracy. Runs trained on to 3M frames (NAME_3m_sK.metrics.jsonl) are
# drawn apart, in curves_3m.png.
#   PRESET=cpu_distinct_objects bash lab/experiments/cpu_distinct/curves.sh    another training preset's folder
#       (docs/results/PRESET), and compare_3m.png: its 3M runs beside cpu_distinct's, labelled by preset
set -euo pipefail
cd "$(dirname "$0")/../../.."
PRESET=${PRESET:-cpu_distinct}
R=docs/results/$PRESET
PANELS=(--metrics episode_return_mean,qa_accuracy,qa_seen_share --baselines none)
declare -A LABEL=([simcore]=SimCore [cpca]="CPC|A" [lstm]=LSTM [nosg]=No-SG [question_only]=question-only)
files=() reports=() curves=()
for kind in simcore cpca lstm nosg question_only; do
  runs=("$R"/"${kind}"_s?.metrics.jsonl) probes=("$R"/posthoc_"${kind}"_s?.json)
  [[ -e ${runs[0]} ]] || continue  # an unmatched glob stays as written
  files+=("${runs[@]}")
  curves+=(--curve "${LABEL[$kind]}=$(IFS=,; echo "${runs[*]}")")
  if [[ -e ${probes[0]} ]]; then reports+=("${LABEL[$kind]}=$(IFS=,; echo "${probes[*]}")"); fi
done
if (( ${#files[@]} )); then  # a preset whose runs all went on to 3M frames has no 1M runs
  python -m agents.probing.plot "${files[@]}" "${PANELS[@]}" --out "$R/curves.png"
  python -m agents.probing.report "${reports[@]}" "${curves[@]}" --curves "$R/qa_curves.png" --markdown /dev/null > /dev/null
fi
long=("$R"/*_3m_s?.metrics.jsonl)
if [[ -e ${long[0]} ]]; then
  python -m agents.probing.plot "${long[@]}" "${PANELS[@]}" --out "$R/curves_3m.png"
fi
if [[ $PRESET != cpu_distinct && -e ${long[0]} ]]; then
  labelled=()
  for f in "${long[@]}" docs/results/cpu_distinct/*_3m_s?.metrics.jsonl; do
    [[ -e $f ]] || continue
    preset=$(basename "$(dirname "$f")") run=$(basename "$f" .metrics.jsonl)
    labelled+=("$preset ${run/_3m_/ }=$f")
  done
  python -m agents.probing.plot "${labelled[@]}" "${PANELS[@]}" --out "$R/compare_3m.png"
fi
