# Issue 15: quickstart_halfcheetahvel_12k_data_seed2.yaml (data seed 2, stage-2 seed 0, 12,000
# stage-2 steps: its stages 0-1 are reused) with a latent of 2 dimensions instead of 8. There
# (bench/test_task_z.py) the encoder puts the target velocity on one dimension, ordered and
# interpolating to the test tasks, and a task's identity on four others without order; a test
# task's own data then lands off the z the decoders were fitted at (-616.8 at z from each test
# task's own SAC batch against -387.9 inferred, over 5 draws). Two dimensions leave room for
# the velocity and little for a code per task. The full model only, on one core.
# On the EPYC (2026-12-24, 77.2 min): the second dimension still a code per task; -643.9 over 5
# draws against -387.9 at 8 dimensions: not kept (docs/benchmarks.md).
experiment: quickstart_halfcheetahvel_12k_data_seed2_latent2
description: the full model of quickstart_halfcheetahvel_12k_data_seed2 with a 2-dimensional z
base: quickstart_halfcheetahvel_12k_data_seed2.yaml  # data seed 2, 12K steps, seed 0, scheduling
set:
  distill.latent_dim: 2
grid:
  method: {grid_search: [full]}
