# Issue 15: quickstart_halfcheetahvel_12k_data_seed1.yaml (the full model and `neither` at 12,000
# stage-2 steps on data seed 1's own SAC data and teachers) with stage-2 seed 1: a second stage-2
# seed where seed 0 put the full model 191 above `neither` (10 draws) and z at the prior mean last.
# `mtbrl quickstart --sweep tune_configs/quickstart_halfcheetahvel_12k_data_seed1_seed1.yaml` (stages
# 0-1 found in the workspace of the data-seed-1 run, else made).
# On the EPYC (2026-12-24, 95.6 min sharing the cores): the full model -676.3 over 10 draws,
# `neither` -873.6, z at the prior mean -954.3: the full model first again (docs/benchmarks.md).
experiment: quickstart_halfcheetahvel_12k_data_seed1_seed1
description: full and neither at 12,000 stage-2 steps on HalfCheetahVel data seed 1, stage-2 seed 1
base: quickstart_halfcheetahvel_12k_data_seed1.yaml  # data seed 1, 12K steps, methods, scheduling
seeds: [1]
