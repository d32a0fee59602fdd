# What `make quickstart` runs: UmazeGoal-M on a laptop, the full model and two comparisons.
# UmazeGoal-M since 2026-12-18: on it the method shows in under 30 minutes on 2 AMX Xeon cores
# (about 45 estimated on an AVX2-only CPU, where Contextual BCQ runs fp32), on 3 data seeds
# (README; docs/benchmarks.md, "UmazeGoal-M at the quickstart preset on 3 data seeds").
# HalfCheetahVel's quickstart, the README's until then: `mtbrl quickstart -d HalfCheetahVel`.
experiment: quickstart
description: UmazeGoal-M end to end on the quickstart preset
distributions: [UmazeGoal-M]
preset: quickstart
seeds: [0]
# Each trial trains on one core and evaluates in its own process: two trials run side by side
# on 2 cores, where a trial with an evaluation bundle held both and left one idle (the same
# returns: the evaluation seeds fix them; docs/benchmarks.md, "Every distribution end to end")
children_per_trial: 0
grid:
  method: {grid_search: [full, contextual_bcq, neither]}
