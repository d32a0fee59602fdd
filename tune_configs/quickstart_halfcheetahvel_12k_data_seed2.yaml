# Issue 15: quickstart_halfcheetahvel_12k_seed0.yaml (the full model and `neither` at 12,000
# stage-2 steps, stage-2 seed 0, side by side on one core each) on data seed 2: stage 0 and stage 1
# rerun with that seed (its own SAC data, its own teachers and ensembles), the third data seed after
# 0 (-521.6 vs `neither` -668.6 over 10 draws) and 1 (-703.7 vs -895.2).
# `mtbrl quickstart --sweep tune_configs/quickstart_halfcheetahvel_12k_data_seed2.yaml` runs it all.
# On the EPYC (2026-12-24, 73.0 min): the full model beats `neither` by 393 over 10 draws (-392.9
# vs -785.6) but z at the prior mean is level with it (-401.6) (docs/benchmarks.md).
experiment: quickstart_halfcheetahvel_12k_data_seed2
description: full and neither at 12,000 stage-2 steps on HalfCheetahVel data seed 2 (its own stages 0-1)
base: quickstart_halfcheetahvel_12k_seed0.yaml  # 12K steps, methods, seed 0, scheduling
data_seeds: [2]
