# Issue 15: quickstart_halfcheetahvel_12k_data_seed2.yaml (data seed 2, stage-2 seed 0, 12,000
# stage-2 steps: its stages 0-1 are reused) with the KL weight beta 1.0 instead of 0.1. There
# (bench/test_task_z.py) the encoder puts the target velocity on one dimension, ordered and
# interpolating to the test tasks, and a task's identity on four others without order; a test
# task's own data then lands off the z the decoders were fitted at (-616.8 at z from each test
# task's own SAC batch against -387.9 inferred, over 5 draws). A KL ten times heavier presses
# the codes without order toward the prior. The full model only, on one core.
# On the EPYC (2026-12-24, 77.6 min): one code dimension left; -508.8 over 5 draws against
# -387.9 at beta 0.1 on the same seeds, below its z at the prior mean: not kept (docs/benchmarks.md).
experiment: quickstart_halfcheetahvel_12k_data_seed2_beta1
description: the full model of quickstart_halfcheetahvel_12k_data_seed2 with beta = 1.0
base: quickstart_halfcheetahvel_12k_data_seed2.yaml  # data seed 2, 12K steps, seed 0, scheduling
set:
  distill.beta: 1.0
grid:
  method: {grid_search: [full]}
