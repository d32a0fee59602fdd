# Issue 15: quickstart_halfcheetahvel_12k_data_seed2.yaml (data seed 2, stage-2 seed 0, 12,000
# stage-2 steps: its stages 0-1 are reused) with Eq. 13's anchor-positive term alone,
# d(q(x_{j->i}), q(c_{i,j})), instead of the hinge on it minus the anchor-negative term plus the
# margin (distill.triplet_form: pull, not the paper's). The hinge is met at m = 2 and at m = 8 by
# sharpening the velocity dimension and then stops pushing, so the per-batch codes stay; the pull
# goes on penalising a code of batch j in z on every pair. The KL distance, as the paper. The
# full model at stage-2 seeds 0 and 1, one core each, beside the KL and the mean-distance runs.
experiment: quickstart_halfcheetahvel_12k_data_seed2_pull
description: the full model of quickstart_halfcheetahvel_12k_data_seed2 with the anchor-positive triplet term alone, seeds 0 and 1
base: quickstart_halfcheetahvel_12k_data_seed2.yaml  # data seed 2, 12K steps, scheduling
set:
  distill.triplet_form: pull
grid:
  method: {grid_search: [full]}
seeds: [0, 1]
