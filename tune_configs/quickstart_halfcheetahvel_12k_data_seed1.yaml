# Issue 15: quickstart_halfcheetahvel_12k_seed0.yaml (the full model and `neither` at 12,000
# stage-2 steps, stage-2 seed 0, side by side on one core each) on data seed 1: stage 0 and stage 1
# rerun with that seed (its own SAC data, its own teachers and ensembles), so the 12K result on the
# EPYC's data seed 0 (both stage-2 seeds met the bar) is checked on data it has not seen.
# `mtbrl quickstart --sweep tune_configs/quickstart_halfcheetahvel_12k_data_seed1.yaml` runs it all.
# On the EPYC (2026-12-24, 90.6 min): the full model beats `neither` by 191 over 10 draws (-703.7
# vs -895.2) and z at the prior mean (-1020.1), 182 below data seed 0 (docs/benchmarks.md).
experiment: quickstart_halfcheetahvel_12k_data_seed1
description: full and neither at 12,000 stage-2 steps on HalfCheetahVel data seed 1 (its own stages 0-1)
base: quickstart_halfcheetahvel_12k_seed0.yaml  # 12K steps, methods, seed 0, scheduling
data_seeds: [1]
