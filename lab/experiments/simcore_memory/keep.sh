#!/usr/bin/env bash
# Copy finished offline runs' small files into docs/results/simcore_memory/NAME (command.txt, curve.png,
# result.json, metrics.jsonl.gz); the weights stay in runs/simcore_memory (paired.py re-scores from them once and
# keeps the answers as scored.json.gz beside the result).
#   bash lab/experiments/simcore_memory/keep.sh NAME [NAME ...]
set -eu
cd "$(dirname "$0")/../../.."
for name in "$@"; do
  src="runs/simcore_memory/$name" dst="docs/results/simcore_memory/$name"
  [ -f "$src/result.json" ] || { echo "$name: no result.json in $src (not finished?)" >&2; exit 1; }
  mkdir -p "$dst"
  cp "$src/command.txt" "$src/curve.png" "$src/result.json" "$dst/"
  gzip -n -c "$src/metrics.jsonl" > "$dst/metrics.jsonl.gz"
  echo "kept $name"
done
