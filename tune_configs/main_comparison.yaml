# Figure 4: the full model vs Contextual BCQ vs batch PEARL on the six distributions.
experiment: main_comparison
description: full model vs Contextual BCQ vs PEARL, test return against epochs
distributions: [AntDir, AntGoal, HumanoidDir-M, UmazeGoal-M, HalfCheetahVel, WalkerParam]
preset: paper
seeds: [0, 1, 2]
grid:
  method: {grid_search: [full, contextual_bcq, pearl]}
