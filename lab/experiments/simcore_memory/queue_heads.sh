#!/usr/bin/env bash
# Issue 31, step 2, the heads as RL trains them, at the forget-gate bias of cpu_distinct_memory:
#   sc400_fb3_hcd   SimCore with cpu_distinct's head (GECO capped at 10, the loss in nats per frame: what
#                   cpu_distinct_memory trains with) instead of the offline default cpu head (uncapped, per value);
#   cpca*           CPC|A's loss (the same simulation network, a contrastive discriminator instead of the ConvDRAW):
#                   does it keep or shed the core's memory?
# Each against the frozen control of its bias and seed (frozen_fb3, frozen_fb3_s1).  Same protocol as
# queue_forget.sh (queue_lib.sh runs them).
#   bash lab/experiments/simcore_memory/queue_heads.sh [RUN ...]   (default: all, in order)
source "$(dirname "$0")/queue_lib.sh"
COMMON="$OFFLINE --core-forget-bias 3"
declare -A ARGS=(
  [sc400_fb3_hcd]="--objective simcore --simcore-updates 400 --head-preset cpu_distinct"
  [cpca400_fb3]="--objective cpca --simcore-updates 400"
  [cpca1500_fb3]="--objective cpca --simcore-updates 1500"
  [cpca400_fb3_s1]="--objective cpca --simcore-updates 400 --seed 1"
)
ORDER=(sc400_fb3_hcd cpca400_fb3 cpca400_fb3_s1 cpca1500_fb3)
run_queue "$@"
