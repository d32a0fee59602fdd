# Figure 11: sensitivity to the triplet margin m.
experiment: triplet_margin
description: the full model with m in {0, 2, 4, 8}
distributions: [AntDir, AntGoal, HumanoidDir-M, UmazeGoal-M, WalkerParam]
preset: paper
seeds: [0, 1, 2]
grid:
  method: full
  distill.margin: {grid_search: [0.0, 2.0, 4.0, 8.0]}
