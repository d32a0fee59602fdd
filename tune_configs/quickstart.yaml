# What `make quickstart` runs: HalfCheetahVel on a laptop, the full model and two comparisons.
experiment: quickstart
description: HalfCheetahVel end to end on the quickstart preset
distributions: [HalfCheetahVel]
preset: quickstart
seeds: [0]
grid:
  method: {grid_search: [full, contextual_bcq, neither]}
