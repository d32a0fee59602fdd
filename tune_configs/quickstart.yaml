# What `make quickstart` runs: UmazeGoal-M on a laptop, the full model and two comparisons.
# UmazeGoal-M since 2026-12-18: on it the method shows, on 3 data seeds (README; docs/benchmarks.md,
# "UmazeGoal-M at the quickstart preset on 3 data seeds"), in 36.6 min on 2 AVX2 EPYC cores
# (Contextual BCQ fp32) and 29.6 on 2 AMX Xeon cores before its present schedule (bf16 VAE).
# HalfCheetahVel's quickstart, the README's until then: `mtbrl quickstart -d HalfCheetahVel`.
experiment: quickstart
description: UmazeGoal-M end to end on the quickstart preset
distributions: [UmazeGoal-M]
preset: quickstart
seeds: [0]
# Each trial trains on its own cores and evaluates in its own process (children_per_trial 0):
# the full model and `neither` side by side on one core each, then Contextual BCQ on two. Its
# step decodes 10 candidate actions per next state through a 512-wide VAE, 3-4x the others'
# (docs/benchmarks.md, "Contextual BCQ on two cores"); on one core beside them it finished
# last, alone, with the other core idle.
children_per_trial: 0
cpus_per_worker: {contextual_bcq: 2}
grid:
  method: {grid_search: [full, neither, contextual_bcq]}
