# What `make quickstart` runs: HalfCheetahVel on a laptop, the full model and two comparisons.
experiment: quickstart
description: HalfCheetahVel end to end on the quickstart preset
distributions: [HalfCheetahVel]
preset: quickstart
seeds: [0]
# Each trial trains on one core and evaluates in its own process: two trials run side by side
# on 2 cores, where a trial with an evaluation bundle held both and left one idle (the same
# returns: the evaluation seeds fix them; docs/benchmarks.md, "Every distribution end to end")
children_per_trial: 0
grid:
  method: {grid_search: [full, contextual_bcq, neither]}
