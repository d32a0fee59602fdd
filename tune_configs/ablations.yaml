# Figure 6: the full model vs no transition relabelling vs no triplet loss vs neither.
experiment: ablations
description: the three ablations of Sec. 5.2 against the full model
distributions: [AntDir, AntGoal, HumanoidDir-M, UmazeGoal-M, HalfCheetahVel, WalkerParam]
preset: paper
seeds: [0, 1, 2]
grid:
  method: {grid_search: [full, no_relabelling, no_triplet, neither]}
