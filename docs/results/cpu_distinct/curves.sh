#!/usr/bin/env bash
# Redraws docs/results/cpu_distinct/{curves,qa_curves}.png from the committed metrics files (nothing is trained).
set -euo pipefail
cd "$(dirname "$0")/../../.."
R=docs/results/cpu_distinct
python -m agents.probing.plot "$R/simcore_s0.metrics.jsonl" "$R/cpca_s0.metrics.jsonl" "$R/lstm_s0.metrics.jsonl" \
  --metrics episode_return_mean,qa_accuracy,qa_seen_share --baselines none --out "$R/curves.png"
python -m agents.probing.report "SimCore=$R/posthoc_simcore_s0.json" "CPC|A=$R/posthoc_cpca_s0.json" \
  "LSTM=$R/posthoc_lstm_s0.json" --curve "SimCore=$R/simcore_s0.metrics.jsonl" --curve "CPC|A=$R/cpca_s0.metrics.jsonl" \
  --curve "LSTM=$R/lstm_s0.metrics.jsonl" --curves "$R/qa_curves.png" \
  --markdown /dev/null > /dev/null
