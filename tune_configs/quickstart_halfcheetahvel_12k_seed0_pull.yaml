# Issue 15: quickstart_halfcheetahvel_12k_seed0.yaml (data seed 0, 12,000 stage-2 steps: its
# stages 0-1 are reused) with Eq. 13's anchor-positive term alone (distill.triplet_form: pull,
# not the paper's), as quickstart_halfcheetahvel_12k_data_seed2_pull.yaml on data seed 2 (see
# there). The full model at stage-2 seeds 0 and 1, one core each, beside the KL-hinge runs of
# quickstart_halfcheetahvel_12k_seed0.yaml and ..._12k_seed1.yaml on the same data.
experiment: quickstart_halfcheetahvel_12k_seed0_pull
description: the full model of quickstart_halfcheetahvel_12k_seed0 with the anchor-positive triplet term alone, seeds 0 and 1
base: quickstart_halfcheetahvel_12k_seed0.yaml  # data seed 0, 12K steps, scheduling
set:
  distill.triplet_form: pull
grid:
  method: {grid_search: [full]}
seeds: [0, 1]
