#!/usr/bin/env bash
# Issue 31, the search for an objective that teaches the encoder shape (docs/notes/2026-12-25-shape-lost-in-the-encoder.md):
# offline networks trained 400 updates by one loss on the scripted explorer's episodes with the agent's Adam at 1e-3
# (so that the encoder moves as far as in the 3M-frame RL runs), each then screened by the linear shape readout on
# the objects-preset SimCore's episodes (lab.diagnostics.readout --reader RUN, 2-10 minutes):
#   sc400_fb3_os16_hcd_cw10_alr3       the preset's SimCore recipe (chroma x11, overshoot 16, 24x18);
#   sc400_fb3_os16_hcd_cw10_td1_alr3   the same with the frame modelled at 48x36;
#   fr400_fb3_emb_cw10_alr3            not SimCore: a deterministic decoder from the frame embedding z_t back to x_t
#                                      (lab.diagnostics.frame_prediction, chroma x11, 48x36): the most direct
#                                      pixel pressure on the encoder, with no posterior to carry the silhouette;
#   fr400_fb3_os16_cw10_alr3           the same decoder from the simulation state s_t^k to x_{t+k} (k in 1..16):
#                                      SimCore's question answered by the mean, no posterior.
#   *_flat                             the same with the encoder's conv head flattened (--preset cpu_small: the
#                                      cpu_distinct network but for conv_head "flatten"): the pooled head's global
#                                      average and max keep no position, so no pixel loss can ask it where a
#                                      silhouette is; frozen_fb3_flat is that network at its initial weights.
#   fr400_fb3_emb_cw10_ew30_alr3      the autoencoder with the silhouette's edge (the chroma mask's dilation minus
#                                      its erosion) weighted 31 more;
#   fr1500_fb3_emb_cw10_alr3          the autoencoder for 1,500 updates; fr3000_fb3_emb_cw10_alr3 for 3,000;
#   pre500_frozen_fb3                 the readout's positive control: the encoder trained 500 updates to name the
#                                      colour and shape of the most visible object (privileged labels,
#                                      lab.diagnostics.encoder_pretrain), then frozen.
# Each run into runs/simcore_memory/NAME (queue_lib.sh; skipped when it has a result.json), its readout into
# docs/results/simcore_memory/shape_readout_NAME.json (skipped when that exists).
#   bash lab/experiments/shape_readout/queue_shape.sh [RUN ...]   (default: all, in order; one core each)
source "$(dirname "$0")/../simcore_memory/queue_lib.sh"
COMMON="$OFFLINE --core-forget-bias 3 --head-preset cpu_distinct --agent-learning-rate 1e-3"
U="--simcore-updates 400"  # the trained runs' updates (frozen has none)
declare -A ARGS=(
  [sc400_fb3_os16_hcd_cw10_alr3]="$U --objective simcore --overshoot 16 --chroma-weight 10"
  [sc400_fb3_os16_hcd_cw10_td1_alr3]="$U --objective simcore --overshoot 16 --chroma-weight 10 --target-downsample 1 --latent-downsample 6"
  [fr400_fb3_emb_cw10_alr3]="$U --objective frames --frame-source embedding --chroma-weight 10"
  [fr400_fb3_os16_cw10_alr3]="$U --objective frames --overshoot 16 --chroma-weight 10"
  [frozen_fb3_flat]="--objective frozen --preset cpu_small"
  [fr400_fb3_emb_cw10_alr3_flat]="$U --objective frames --frame-source embedding --chroma-weight 10 --preset cpu_small"
  [sc400_fb3_os16_hcd_cw10_alr3_flat]="$U --objective simcore --overshoot 16 --chroma-weight 10 --preset cpu_small"
  [fr400_fb3_emb_cw10_ew30_alr3]="$U --objective frames --frame-source embedding --chroma-weight 10 --edge-weight 30"
  [fr1500_fb3_emb_cw10_alr3]="--simcore-updates 1500 --objective frames --frame-source embedding --chroma-weight 10"
  [fr3000_fb3_emb_cw10_alr3]="--simcore-updates 3000 --objective frames --frame-source embedding --chroma-weight 10"
  [pre500_frozen_fb3]="--objective frozen --encoder-pretrain-updates 500"
)
ORDER=(sc400_fb3_os16_hcd_cw10_alr3 sc400_fb3_os16_hcd_cw10_td1_alr3 fr400_fb3_emb_cw10_alr3 fr400_fb3_os16_cw10_alr3
  frozen_fb3_flat fr400_fb3_emb_cw10_alr3_flat sc400_fb3_os16_hcd_cw10_alr3_flat pre500_frozen_fb3
  fr400_fb3_emb_cw10_ew30_alr3 fr1500_fb3_emb_cw10_alr3 fr3000_fb3_emb_cw10_alr3)
[ $# -gt 0 ] && ORDER=("$@")
for name in "${ORDER[@]}"; do
  run_queue "$name"
  shape_readout "$name"
done
