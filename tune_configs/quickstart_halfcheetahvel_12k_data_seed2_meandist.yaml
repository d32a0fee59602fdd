# Issue 15: quickstart_halfcheetahvel_12k_data_seed2.yaml (data seed 2, 12,000 stage-2 steps: its
# stages 0-1 are reused) with the triplet distance of Eq. 13 taken between the posterior means,
# 0.5 ||mu_p - mu_q||^2, instead of the KL (distill.triplet_distance: mean, not the paper's).
# Under the KL the margin is met by sharpening the posterior along one axis, so each batch keeps
# a code of its own (bench/test_task_z.py: a test task's own data lands off the z the decoders
# were fitted at); between the means only moving them meets it, which Eq. 14's prior resists.
# The full model at stage-2 seeds 0 and 1, one core each, beside the KL runs of
# quickstart_halfcheetahvel_12k_data_seed2.yaml and ..._seed1.yaml.
# On the EPYC (2026-12-24, 67.1 min with its stages 0-1 rerun): last evaluations -719.4 and
# -637.4 (the hinge's -422.5 and -769.8), z at the prior mean -972.5: not kept (docs/benchmarks.md).
experiment: quickstart_halfcheetahvel_12k_data_seed2_meandist
description: the full model of quickstart_halfcheetahvel_12k_data_seed2 with the triplet distance between posterior means, seeds 0 and 1
base: quickstart_halfcheetahvel_12k_data_seed2.yaml  # data seed 2, 12K steps, scheduling
set:
  distill.triplet_distance: mean
grid:
  method: {grid_search: [full]}
seeds: [0, 1]
