# Issue 15: quickstart_halfcheetahvel_12k_seed0.yaml (data seed 0, stage-2 seed 0, 12,000 stage-2
# steps: its stages 0-1 are reused) with `distill.lr_schedule: cosine`, the data seed 2 run's
# change (quickstart_halfcheetahvel_12k_data_seed2_cosine.yaml) on a second data seed, whose
# constant-rate full model scored -521.6 over 10 draws (`neither` -668.6, z at the prior mean
# -941.9) and failed on training tasks 7 and 2 with the task known. The full model only.
# On the EPYC (2026-12-24): -608.3 over 10 draws, 87 below the constant rate: not kept.
experiment: quickstart_halfcheetahvel_12k_seed0_cosine
description: the full model of quickstart_halfcheetahvel_12k_seed0 (data seed 0) with a cosine learning rate
base: quickstart_halfcheetahvel_12k_seed0.yaml  # data seed 0, 12K steps, seed 0, scheduling
set:
  distill.lr_schedule: cosine
grid:
  method: {grid_search: [full]}
