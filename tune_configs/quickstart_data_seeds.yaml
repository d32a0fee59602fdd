# Issue 14's robustness check: the quickstart's three methods on data seeds 1 and 2 (stage 0 and
# stage 1 rerun with each seed: its own SAC data, its own teachers). Data seed 0's trials are the
# quickstart's own (tune_configs/quickstart.yaml, the same configuration and seed): together the
# two sweeps give docs/benchmarks.md's 3-data-seed table.
experiment: quickstart_data_seeds
description: full, Contextual BCQ and neither on HalfCheetahVel at the quickstart preset, data seeds 1-2
distributions: [HalfCheetahVel]
preset: quickstart
seeds: [0]
data_seeds: [1, 2]
grid:
  method: {grid_search: [full, neither, contextual_bcq]}  # one at a time on 2 cores: the long one last
