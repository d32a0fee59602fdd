# Issue 15: `neither` beside quickstart_halfcheetahvel_12k_data_seed2_zmean.yaml: the same data,
# seed and 12,000 stage-2 steps with `distill.policy_z: mean` (the ablation's G_D and xi_D are
# fitted at, and act with, the posterior mean of z too), so the full model is compared with
# its ablation under the same setting (`neither` with posterior samples: -785.6 over 10 draws).
# On the EPYC (2026-12-24): it stands, -951.0 over 5 draws (docs/benchmarks.md).
experiment: quickstart_halfcheetahvel_12k_data_seed2_zmean_neither
description: neither of quickstart_halfcheetahvel_12k_data_seed2 with G_D and xi_D at the posterior mean of z
base: quickstart_halfcheetahvel_12k_data_seed2_zmean.yaml  # data seed 2, 12K steps, policy_z mean
grid:
  method: {grid_search: [neither]}
