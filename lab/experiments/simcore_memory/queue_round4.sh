#!/usr/bin/env bash
# Issue 31, step 2, round 4 (fourth session): losses that ask the state for memory, at the forget-gate bias of
# cpu_distinct_memory and with the head the RL preset trains (--head-preset cpu_distinct) unless said otherwise:
#   sc400_fb3_os16_hcd  the paper's overshoot of 16 alone: 43% of the objects in a target frame then have to be
#                       remembered (15% at 4);
#   sc400_fb3_os16_hcd_rw30   the same, the ConvDRAW's squared error weighted 31 times on the pixels of objects
#                       the simulation must remember (out of view at its start, in view before; privileged: from
#                       the segmentation): does a loss that pays for memory make a state that remembers?
#   sc400_fb3_os16_hcd_ow10   the same, weighted 11 times on every object pixel (objects are ~4% of the values):
#                       a likelihood that must model objects, memory or not;
#   sc400_fb3_os16_hcd_td6    overshoot 16, the frame modelled at 8x6 (target ÷6, latent grid ÷1): a coarse colour
#                       layout the simulation can predict without placing an object to the pixel (unprivileged);
#   col400_fb3_os16     not SimCore: the same simulation network, overshoot 16, predicting the chroma-weighted
#                       colour histogram of the frame it reaches (lab.diagnostics.colour_content): what will be
#                       seen, not where, so remembering a colour pays without placing it;
#   sc400_fb3_os16_hcd_cw10   ow10 without the segmentation: pixels whose chroma is >= 0.15 weighted 11 times
#                       (lab.diagnostics.supervised.chroma_weights; misses white objects): a likelihood an RL
#                       agent could train with;
#   *_s1, *_s2          other seeds (rooms, explorer, batches and initial weights), against frozen_fb3_s1 / _s2;
#   sc400_fb3_hcd_cw10  cw10 at the preset's overshoot of 4: does the weight need the paper's 16?
#   sc400_fb3_os16_hcd_cw10_td1   cw10 with the frame modelled at 48x36 (latent grid kept at 8x6): shape?
# Each against the frozen control of its bias and seed (frozen_fb3, frozen_fb3_s1, frozen_fb3_s2).  Same protocol
# as queue_forget.sh (queue_lib.sh runs them).
#   bash lab/experiments/simcore_memory/queue_round4.sh [RUN ...]   (default: all, in order)
source "$(dirname "$0")/queue_lib.sh"
COMMON="$OFFLINE --core-forget-bias 3"
declare -A ARGS=(
  [sc400_fb3_os16_hcd]="--objective simcore --simcore-updates 400 --head-preset cpu_distinct --overshoot 16"
  [sc400_fb3_os16_hcd_rw30]="--objective simcore --simcore-updates 400 --head-preset cpu_distinct --overshoot 16 --remembered-weight 30"
  [sc400_fb3_os16_hcd_ow10]="--objective simcore --simcore-updates 400 --head-preset cpu_distinct --overshoot 16 --object-weight 10"
  [sc400_fb3_os16_hcd_ow10_s1]="--objective simcore --simcore-updates 400 --head-preset cpu_distinct --overshoot 16 --object-weight 10 --seed 1"
  [sc400_fb3_os16_hcd_ow10_s2]="--objective simcore --simcore-updates 400 --head-preset cpu_distinct --overshoot 16 --object-weight 10 --seed 2"
  [sc400_fb3_os16_hcd_cw10]="--objective simcore --simcore-updates 400 --head-preset cpu_distinct --overshoot 16 --chroma-weight 10"
  [sc400_fb3_os16_hcd_cw10_s1]="--objective simcore --simcore-updates 400 --head-preset cpu_distinct --overshoot 16 --chroma-weight 10 --seed 1"
  [sc400_fb3_os16_hcd_cw10_s2]="--objective simcore --simcore-updates 400 --head-preset cpu_distinct --overshoot 16 --chroma-weight 10 --seed 2"
  [sc400_fb3_hcd_cw10]="--objective simcore --simcore-updates 400 --head-preset cpu_distinct --chroma-weight 10"
  [sc400_fb3_os16_hcd_cw10_td1]="--objective simcore --simcore-updates 400 --head-preset cpu_distinct --overshoot 16 --chroma-weight 10 --target-downsample 1 --latent-downsample 6"
  [col400_fb3_os16]="--objective colour --simcore-updates 400 --head-preset cpu_distinct --overshoot 16"
  [sc400_fb3_os16_hcd_td6]="--objective simcore --simcore-updates 400 --head-preset cpu_distinct --overshoot 16 --target-downsample 6 --latent-downsample 1"
)
ORDER=(sc400_fb3_os16_hcd sc400_fb3_os16_hcd_rw30 sc400_fb3_os16_hcd_ow10 sc400_fb3_os16_hcd_cw10
  sc400_fb3_os16_hcd_ow10_s1 sc400_fb3_os16_hcd_cw10_s1 sc400_fb3_os16_hcd_ow10_s2 sc400_fb3_os16_hcd_cw10_s2
  sc400_fb3_hcd_cw10 sc400_fb3_os16_hcd_cw10_td1 col400_fb3_os16 sc400_fb3_os16_hcd_td6)
run_queue "$@"
