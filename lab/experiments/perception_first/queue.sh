#!/usr/bin/env bash
# Issue 31, perception first: does a predictive loss teach the core to remember what a perceiving encoder sees?
# No loss tried teaches the encoder shape in an RL run's budget (docs/notes/2026-12-25-shape-search-pixel-losses.md),
# so every agent's probe reads shape at its random weights' level and the memory question cannot be asked.  Here
# the encoder is taught colour and shape first (500 updates on privileged labels, lab.diagnostics.encoder_pretrain;
# a deviation from the paper, which trains it end to end) and then frozen; SimCore or CPC|A then trains the core
# (and its head) alone, and the offline QA probe reads the detached final state (seen questions split by how long
# ago their objects were last in view: by_recency).  The control is the same pretrained encoder with the core at
# its initial weights (pre500_frozen_fb3, the shape readout's positive control, re-run here so that the pair shares
# one machine's episodes):
#   pre500_frozen_fb3              pretrained encoder, core at its initial weights (nothing else trains);
#   pre500_sc1500_os16_cw10_fenc   the same encoder frozen, SimCore (overshoot 16, chroma x11) 1,500 updates;
#   pre500_cpca1500_os16_fenc      the same encoder frozen, CPC|A (overshoot 16) 1,500 updates;
#   pre500_qa1500_fenc             the same encoder frozen, the core trained by the QA loss itself with the probe
#                                  (No-SG's oracle path, no --probe-after): how much more a core can hold;
#   *_s1, *_s2                     the same on seeds 1 and 2 (each its own rooms, pretraining and initial weights);
#   pre500_sc625_os16_cw10_fenc_alr4  SimCore at the RL run's budget: 625 updates (1M frames) at its Adam rate 1e-4.
# Each run into runs/simcore_memory/NAME (queue_lib.sh; skipped when it has a result.json), then the linear shape
# readout on the objects-preset SimCore's episodes into docs/results/simcore_memory/shape_readout_NAME.json.
#   bash lab/experiments/perception_first/queue.sh [RUN ...]   (default: all, in order; one core each)
source "$(dirname "$0")/../simcore_memory/queue_lib.sh"
COMMON="$OFFLINE --core-forget-bias 3 --head-preset cpu_distinct --agent-learning-rate 1e-3 --encoder-pretrain-updates 500"
U="--simcore-updates 1500 --freeze-encoder"
declare -A ARGS=(
  [pre500_frozen_fb3]="--objective frozen"
  [pre500_sc1500_os16_cw10_fenc]="$U --objective simcore --overshoot 16 --chroma-weight 10"
  [pre500_cpca1500_os16_fenc]="$U --objective cpca --overshoot 16"
  [pre500_qa1500_fenc]="--objective qa --freeze-encoder"
  [pre500_frozen_fb3_s1]="--objective frozen --seed 1"
  [pre500_sc1500_os16_cw10_fenc_s1]="$U --objective simcore --overshoot 16 --chroma-weight 10 --seed 1"
  [pre500_cpca1500_os16_fenc_s1]="$U --objective cpca --overshoot 16 --seed 1"
  [pre500_frozen_fb3_s2]="--objective frozen --seed 2"
  [pre500_sc1500_os16_cw10_fenc_s2]="$U --objective simcore --overshoot 16 --chroma-weight 10 --seed 2"
  [pre500_sc625_os16_cw10_fenc_alr4]="--simcore-updates 625 --freeze-encoder --agent-learning-rate 1e-4 --objective simcore --overshoot 16 --chroma-weight 10"
)
ORDER=(pre500_frozen_fb3 pre500_sc1500_os16_cw10_fenc pre500_cpca1500_os16_fenc pre500_qa1500_fenc
  pre500_frozen_fb3_s1 pre500_sc1500_os16_cw10_fenc_s1 pre500_cpca1500_os16_fenc_s1 pre500_frozen_fb3_s2
  pre500_sc1500_os16_cw10_fenc_s2 pre500_sc625_os16_cw10_fenc_alr4)
[ $# -gt 0 ] && ORDER=("$@")
for name in "${ORDER[@]}"; do
  [ "$name" = pre500_qa1500_fenc ] && COMMON=${COMMON/ --probe-after/}  # the QA loss trains the core: no probe_after
  run_queue "$name"
  shape_readout "$name"
done
