# Issue 15: quickstart_halfcheetahvel_12k_data_seed2.yaml (data seed 2, stage-2 seed 0, 12,000
# stage-2 steps: its stages 0-1 are reused) with the triplet margin m = 8 instead of 2 (Figure
# 11's largest). There (bench/test_task_z.py --show-z) the encoder keeps a code per training batch
# on 2-4 latent dimensions, and Eq. 13 is what argues against it: its anchor shares its
# state-actions with the negative, so a code of the batch pulls the anchor toward the negative.
# At m = 2 the triplet term ends at 0.25 (from 5.3): satisfied, it no longer pushes. At m = 8 it
# stays active. The full model only, on one core.
# On the EPYC (2026-12-24, 44.3 min): the term ends at 0.49, met by a sharper velocity dimension;
# the four code dimensions stay; -509.6 over 5 draws against -387.9 at m = 2: not kept
# (docs/benchmarks.md).
experiment: quickstart_halfcheetahvel_12k_data_seed2_margin8
description: the full model of quickstart_halfcheetahvel_12k_data_seed2 with the triplet margin 8
base: quickstart_halfcheetahvel_12k_data_seed2.yaml  # data seed 2, 12K steps, seed 0, scheduling
set:
  distill.margin: 8.0
grid:
  method: {grid_search: [full]}
