#!/usr/bin/env bash
# Issue 31, step 2, third round (2026-12-24, third session), all at the core's forget-gate bias 3:
#   sc400_fb3_td1   the frame modelled at 48x36 (--target-downsample 1, the paper's) with the latent grid kept at
#                   8x6 (--latent-downsample 6): can the generative loss make the state hold shape, which no run moved?
#   sc1500_fb3      bias 3 alone for the issue's 1,500 SimCore updates: does the gain at 400 grow or fade?
#   frozen_fb3_s2, sc400_fb3_s2   a third seed of the 400-update comparison.
# Same protocol as queue_forget.sh (one thread, one run at a time; queue_lib.sh runs them).
#   bash lab/experiments/simcore_memory/queue_round3.sh [RUN ...]   (default: all, in order)
source "$(dirname "$0")/queue_lib.sh"
COMMON="$OFFLINE --core-forget-bias 3"
declare -A ARGS=(
  [sc400_fb3_td1]="--objective simcore --simcore-updates 400 --target-downsample 1 --latent-downsample 6"
  [sc1500_fb3]="--objective simcore --simcore-updates 1500"
  [frozen_fb3_s2]="--objective frozen --seed 2"
  [sc400_fb3_s2]="--objective simcore --simcore-updates 400 --seed 2"
)
ORDER=(sc400_fb3_td1 sc1500_fb3 frozen_fb3_s2 sc400_fb3_s2)
run_queue "$@"
