# Issue 15: quickstart_halfcheetahvel_12k_data_seed2.yaml (data seed 2, stage-2 seed 0, 12,000
# stage-2 steps: its stages 0-1 are reused) with the distillation's learning rate decayed from
# 3e-3 to 0 over the run (`distill.lr_schedule: cosine`) instead of held: there the student's
# G_D is 0.053-0.080 from the teachers' decoders (summed over the 6 dimensions) and its closed
# loop fails on training tasks 0, 3 and 8; its error fell little from 8K to 12K steps at the
# constant rate, and a G_D fitted at the posterior mean of z had the same error
# (quickstart_halfcheetahvel_12k_data_seed2_zmean.yaml), so it is not z's noise.
# The full model only, on one core.
# On the EPYC (2026-12-24): G_D's error a quarter lower (0.041-0.061), one training task failing
# instead of three, but the full model -487.2 over 10 draws, 94 below the constant rate: not kept.
experiment: quickstart_halfcheetahvel_12k_data_seed2_cosine
description: the full model of quickstart_halfcheetahvel_12k_data_seed2 with a cosine learning rate
base: quickstart_halfcheetahvel_12k_data_seed2.yaml  # data seed 2, 12K steps, seed 0, scheduling
set:
  distill.lr_schedule: cosine
grid:
  method: {grid_search: [full]}
