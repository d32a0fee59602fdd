# Issue 15: quickstart_halfcheetahvel_12k_seed0.yaml (data seed 0, stage-2 seed 0, 12,000 stage-2
# steps: its stages 0-1 are reused) with the triplet margin m = 8 instead of 2, as
# quickstart_halfcheetahvel_12k_data_seed2_margin8.yaml on data seed 2 (see there). The full
# model only, on one core.
# On the EPYC (2026-12-24, 41.2 min): the codes stay; -503.3 over 5 draws against -509.3 at
# m = 2: not kept (docs/benchmarks.md).
experiment: quickstart_halfcheetahvel_12k_seed0_margin8
description: the full model of quickstart_halfcheetahvel_12k_seed0 with the triplet margin 8
base: quickstart_halfcheetahvel_12k_seed0.yaml  # data seed 0, 12K steps, seed 0, scheduling
set:
  distill.margin: 8.0
grid:
  method: {grid_search: [full]}
