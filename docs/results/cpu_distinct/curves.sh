#!/usr/bin/env bash
# Redraws docs/results/cpu_distinct/{curves,qa_curves}.png from the committed metrics files (nothing is trained).
# Every NAME_sK.metrics.jsonl of SimCore, CPC|A and LSTM in the folder is drawn: one line per run in curves.png,
# the mean across a kind's seeds (their range shaded) in qa_curves.png.
set -euo pipefail
cd "$(dirname "$0")/../../.."
R=docs/results/cpu_distinct
runs() { ls "$R"/"$1"_s?.metrics.jsonl | paste -sd, -; }
python -m agents.probing.plot $(ls "$R"/{simcore,cpca,lstm}_s?.metrics.jsonl) \
  --metrics episode_return_mean,qa_accuracy,qa_seen_share --baselines none --out "$R/curves.png"
python -m agents.probing.report "SimCore=$(ls "$R"/posthoc_simcore_s?.json | paste -sd, -)" \
  "CPC|A=$(ls "$R"/posthoc_cpca_s?.json | paste -sd, -)" "LSTM=$(ls "$R"/posthoc_lstm_s?.json | paste -sd, -)" \
  --curve "SimCore=$(runs simcore)" --curve "CPC|A=$(runs cpca)" --curve "LSTM=$(runs lstm)" --curves "$R/qa_curves.png" \
  --markdown /dev/null > /dev/null
