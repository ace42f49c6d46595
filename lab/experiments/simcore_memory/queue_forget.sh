#!/usr/bin/env bash
# Issue 31, step 2, second round: does keeping the core's timescale (a forget-gate bias of 3 at initialisation,
# sigmoid(3) = 0.95 kept a step) let SimCore's state beat the same network at its initial weights on objects
# last seen 5+ steps ago?  Each control is the frozen network with the same bias.  One run at a time, one thread;
# a stopped run starts again (queue_lib.sh).  A later --seed overrides COMMON's (argparse
# keeps the last): the _s1 runs are other rooms, explorer, batches and initial weights.
#   bash lab/experiments/simcore_memory/queue_forget.sh [RUN ...]   (default: all, in order)
source "$(dirname "$0")/queue_lib.sh"
COMMON="$OFFLINE"
COMBO="--objective simcore --overshoot 16 --head-learning-rate 1e-3 --lambda-max 100 --spatial-condition"
declare -A ARGS=(
  [frozen_fb3]="--objective frozen --core-forget-bias 3"
  [sc400_combo100_fb3]="$COMBO --simcore-updates 400 --core-forget-bias 3"
  [sc400_combo100_fb3_frozencore]="$COMBO --simcore-updates 400 --core-forget-bias 3 --freeze-core"
  [sc400_fb3]="--objective simcore --simcore-updates 400 --core-forget-bias 3"
  [frozen_fb3_s1]="--objective frozen --core-forget-bias 3 --seed 1"
  [sc400_fb3_s1]="--objective simcore --simcore-updates 400 --core-forget-bias 3 --seed 1"
  [sc1500_combo100_fb3]="$COMBO --simcore-updates 1500 --core-forget-bias 3"
  [sc1500_combo100]="$COMBO --simcore-updates 1500"
)
ORDER=(frozen_fb3 sc400_combo100_fb3 sc400_combo100_fb3_frozencore sc1500_combo100_fb3 sc400_fb3 frozen_fb3_s1 sc400_fb3_s1 sc1500_combo100)
run_queue "$@"
