#!/usr/bin/env bash
# Calibrates the shipped agents' probes (issue 33, item 1): for each checkpoints/KIND_cpu_distinct, fits the
# temperatures (one per level, and a pooled one) of its online and post-hoc probes on held-out rooms (seed 0, blocks 200+level) and checks it on others
# (blocks 300+level), writing T beside each probe (calibration.json, posthoc/config.json) and the report to
# docs/results/calibration/KIND.json; then rebuilds the README table (table.py). One torch thread.
#   bash lab/experiments/calibration/calibrate.sh [KIND ...]      default: simcore lstm cpca nosg
# Budget from FIT and CHECK (episodes per level). The committed reports: simcore FIT=150 CHECK=300 (13 minutes on a
# shared core), lstm, cpca and nosg FIT=60 CHECK=120 (3 to 5 minutes each), what the session's budget allowed.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export MUJOCO_GL=${MUJOCO_GL:-egl}
R=docs/results/calibration
FIT=${FIT:-150} CHECK=${CHECK:-300}
kinds=("$@")
[[ ${#kinds[@]} -gt 0 ]] || kinds=(simcore lstm cpca nosg)
for kind in "${kinds[@]}"; do
  cmd=(python -m agents.probe calibrate --checkpoint "checkpoints/${kind}_cpu_distinct" --episodes "$FIT"
    --check-episodes "$CHECK" --seed 0 --threads 1 --json)
  "${cmd[@]}" > "$R/$kind.json.tmp"
  python - "$R/$kind.json.tmp" "$(git rev-parse --short HEAD)" "${cmd[*]}" <<'PY'
import json, sys
path, commit, command = sys.argv[1:]
report = json.load(open(path))
report |= {"commit": commit, "command": command}
open(path, "w").write(json.dumps(report, indent=2) + "\n")
PY
  mv "$R/$kind.json.tmp" "$R/$kind.json"
done
PYTHONPATH=. python lab/experiments/calibration/table.py  # a script: the project is imported from here
