# Issue 15: quickstart_halfcheetahvel_12k_data_seed2.yaml (data seed 2, stage-2 seed 0, 12,000
# stage-2 steps: its stages 0-1 are reused) with the students' G_D and xi_D fitted at, and every
# head acting with, the posterior mean of z (`distill.policy_z: mean`) instead of a posterior
# sample: on that run the decoder fails on training tasks 0, 3 and 8 with the task known, and z at
# the prior mean draws level with the inferred z (-401.6 vs -392.9); G_D trained on samples whose
# std (0.15-0.21) is the distance between neighbouring tasks is fitted to a blend of teachers.
# The full model only, on one core (`neither` of the same data: -785.6 over 10 draws).
# On the EPYC (2026-12-24): G_D's error the same (0.054-0.088), the full model -611.0 over 10
# draws (218 below z sampled), standing at z = 0 (-938.8): not kept (docs/benchmarks.md).
experiment: quickstart_halfcheetahvel_12k_data_seed2_zmean
description: the full model of quickstart_halfcheetahvel_12k_data_seed2 with G_D and xi_D at the posterior mean of z
base: quickstart_halfcheetahvel_12k_data_seed2.yaml  # data seed 2, 12K steps, seed 0, scheduling
set:
  distill.policy_z: mean
grid:
  method: {grid_search: [full]}
