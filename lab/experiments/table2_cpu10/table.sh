#!/usr/bin/env bash
# Regenerates docs/results/table2_cpu10.{md,png} (README, "In ten-shape rooms") from the committed result files.
set -euo pipefail
cd "$(dirname "$0")/../../.."
R=docs/results/table2_cpu10
python -m agents.probing.report \
  "SimCore, ten-shape room, online probe=$R/eval_simcore_cpu10.json" \
  "CPC|A, ten-shape room, online probe=$R/eval_cpca_cpu10.json" \
  "No-SG oracle, ten-shape room, online probe=$R/eval_nosg_cpu10.json" \
  "question-only agent, ten-shape room, online probe=$R/eval_question_only_cpu10.json" \
  "SimCore, ten-shape room, post-hoc=$R/posthoc_simcore_cpu10.json" \
  "CPC|A, ten-shape room, post-hoc (2000 rooms, 4000 updates)=$R/posthoc_cpca_cpu10_2k.json" \
  "No-SG oracle, ten-shape room, post-hoc=$R/posthoc_nosg_cpu10.json" \
  "SimCore (50-shape training), post-hoc in ten-shape rooms=$R/posthoc_simcore_cpu_on_cpu10.json" \
  "LSTM (50-shape training), post-hoc in ten-shape rooms=$R/posthoc_lstm_cpu_on_cpu10.json" \
  "untrained SimCore, post-hoc in ten-shape rooms=$R/posthoc_untrained_simcore_on_cpu10.json" \
  --markdown $R/table2_cpu10.md --figure $R/table2_cpu10.png
