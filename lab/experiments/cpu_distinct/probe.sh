# Sourced by score.sh and readers.sh: the post-hoc probe of Table 2's rows, so that every row and every reader
# square cell is trained and scored with the same settings.
#   posthoc_probe RUN [ARGS ...] > OUT.json     ARGS: e.g. --out runs/probes/NAME, or --reader CHECKPOINT
# Budget from TRAIN_ROOMS, TEST_ROOMS and UPDATES (the committed rows: 2000, 300 and 6000).
posthoc_probe() {
  local run=$1
  shift
  python -m agents.probe run --checkpoint "$run" --train-episodes "${TRAIN_ROOMS:?}" --test-episodes "${TEST_ROOMS:?}" \
    --seed 0 --updates "${UPDATES:?}" --lr 3e-3 --decoding-steps 3 --control none --no-compositional --threads 1 \
    "$@" --json
}
