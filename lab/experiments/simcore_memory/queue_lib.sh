# Sourced by the queue_*.sh scripts here: runs ORDER's offline runs one after another with COMMON and ARGS[name],
# each into runs/simcore_memory/NAME, skipping those with a result.json.  Every run here uses --probe-after, which
# cannot resume (lab.diagnostics.supervised refuses --resume for it): a run stopped mid-way starts again from
# scratch.  WAIT_PID: wait for that process (a queue already under way) first.  QUEUE_PID_FILE: write this queue's
# own pid there (the pid to kill to stop it after its current run; `$!` of a nohup wrapper may not be it).
# `shape_readout NAME` (below) adds a finished run's linear shape readout.
# Sourcing it moves to the repository's root, sets the one-thread headless environment and OFFLINE, the flags
# every offline run here shares (a script's COMMON starts from it); `run_queue "$@"` runs the named runs instead
# of ORDER when some are given.
set -u
cd "$(dirname "${BASH_SOURCE[0]}")/../../.."
export MUJOCO_GL=egl OMP_NUM_THREADS=1
OFFLINE="--room distinct_small --preset cpu_distinct --agent-learning-rate 1e-4 --train-episodes 3000 --test-episodes 500 --updates 1500 --seed 0 --threads 1 --episode-cache runs/cache --probe-after"
run_queue() {
  [ $# -gt 0 ] && ORDER=("$@")
  [ -n "${QUEUE_PID_FILE:-}" ] && echo $$ > "$QUEUE_PID_FILE"
  [ -n "${WAIT_PID:-}" ] && while kill -0 "$WAIT_PID" 2>/dev/null; do sleep 10; done
  local name out cmd
  for name in "${ORDER[@]}"; do
    out="runs/simcore_memory/$name"
    [ -f "$out/result.json" ] && { echo "== $name done"; continue; }
    mkdir -p "$out"
    cmd="python -m lab.diagnostics.supervised $COMMON ${ARGS[$name]} --out $out --json"
    echo "MUJOCO_GL=egl OMP_NUM_THREADS=1 $cmd" > "$out/command.txt"
    echo "== $name $(date -u +%H:%M)"
    $cmd > "$out/stdout.json" 2> "$out/stderr.log" || { echo "== $name FAILED"; tail -c 600 "$out/stderr.log"; }
  done
}
# shape_readout NAME: the linear shape readout of the finished run runs/simcore_memory/NAME on READER_OF's episodes
# (default: the objects-preset SimCore) into docs/results/simcore_memory/shape_readout_NAME.json; skipped when that
# file exists or the run has no result.json.
shape_readout() {
  local name=$1 out=docs/results/simcore_memory/shape_readout_$1.json
  [ -s "$out" ] && { echo "== $name readout done"; return 0; }
  [ -f "runs/simcore_memory/$name/result.json" ] || return 0
  echo "== $name readout $(date -u +%H:%M)"
  python -m lab.diagnostics.readout --checkpoint "${READER_OF:-checkpoints/pending/simcore_cpu_distinct_objects_s0}" \
    --reader "runs/simcore_memory/$name" --target shape --min-pixels 50 --lags 10 --json > "$out.part" \
    && mv "$out.part" "$out"
}
