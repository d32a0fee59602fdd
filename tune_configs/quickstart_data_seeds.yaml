# Issue 14's robustness check: the quickstart's three methods on data seeds 1 and 2 (stage 0 and
# stage 1 rerun with each seed: its own SAC data, its own teachers). Data seed 0's trials are the
# quickstart's own (tune_configs/quickstart.yaml, the same configuration and seed): together the
# two sweeps give docs/benchmarks.md's 3-data-seed table.
# `mtbrl quickstart --sweep tune_configs/quickstart_data_seeds.yaml -d NAME` runs it on another
# distribution, with the final table (mean ± std over the two data seeds) and z at the prior mean.
experiment: quickstart_data_seeds
description: full, Contextual BCQ and neither on UmazeGoal-M at the quickstart preset, data seeds 1-2
distributions: [UmazeGoal-M]
preset: quickstart
seeds: [0]
data_seeds: [1, 2]
children_per_trial: 0  # as tune_configs/quickstart.yaml: two trials side by side on 2 cores
grid:
  # the longest trial (Contextual BCQ) second, as in quickstart.yaml: it starts with the first pair
  method: {grid_search: [full, contextual_bcq, neither]}
