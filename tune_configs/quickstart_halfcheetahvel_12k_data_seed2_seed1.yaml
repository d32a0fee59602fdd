# Issue 15: quickstart_halfcheetahvel_12k_data_seed2.yaml (the full model and `neither` at 12,000
# stage-2 steps on data seed 2's own SAC data and teachers) with stage-2 seed 1: is z at the prior
# mean drawing level with the inferred z (seed 0: -401.6 against -392.9) the data's or the seed's?
# `mtbrl quickstart --sweep tune_configs/quickstart_halfcheetahvel_12k_data_seed2_seed1.yaml` (stages
# 0-1 found in the workspace of the data-seed-2 run, else made).
# On the EPYC (2026-12-24, 49.3 min): z at the prior mean (-422.8 over 3 draws) beats the full model
# (-633.5 over 5), which beats `neither` (-728.4): the data's, not the seed's (docs/benchmarks.md).
experiment: quickstart_halfcheetahvel_12k_data_seed2_seed1
description: full and neither at 12,000 stage-2 steps on HalfCheetahVel data seed 2, stage-2 seed 1
base: quickstart_halfcheetahvel_12k_data_seed2.yaml  # data seed 2, 12K steps, methods, scheduling
seeds: [1]
