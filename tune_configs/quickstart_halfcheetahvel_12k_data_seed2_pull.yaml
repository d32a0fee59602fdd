# Issue 15: quickstart_halfcheetahvel_12k_data_seed2.yaml (data seed 2, stage-2 seed 0, 12,000
# stage-2 steps: its stages 0-1 are reused) with Eq. 13's anchor-positive term alone,
# d(q(x_{j->i}), q(c_{i,j})), instead of the hinge on it minus the anchor-negative term plus the
# margin (distill.triplet_form: pull, not the paper's). The hinge is met at m = 2 and at m = 8 by
# sharpening the velocity dimension and then stops pushing, so the per-batch codes stay; the pull
# goes on penalising a code of batch j in z on every pair. The KL distance, as the paper. The
# full model at stage-2 seeds 0 and 1, one core each, beside the KL and the mean-distance runs.
# On the EPYC (2026-12-25, 51.7 min with its stages 0-1 rerun): last evaluations -501.0 and -493.8
# (the hinge's -422.5 and -769.8), over 5 draws -400.4 and -570.2 (-387.9 and -633.5); z at the
# prior mean -390.2 and -346.2; a test batch's own z lands near its nearest training task's: not
# the default, the paper's hinge stays (docs/benchmarks.md).
experiment: quickstart_halfcheetahvel_12k_data_seed2_pull
description: the full model of quickstart_halfcheetahvel_12k_data_seed2 with the anchor-positive triplet term alone, seeds 0 and 1
base: quickstart_halfcheetahvel_12k_data_seed2.yaml  # data seed 2, 12K steps, scheduling
set:
  distill.triplet_form: pull
grid:
  method: {grid_search: [full]}
seeds: [0, 1]
