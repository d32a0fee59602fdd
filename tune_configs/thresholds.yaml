# The relabelling thresholds: sigma_threshold of the reward ensemble and, where tasks differ in
# dynamics (WalkerParam only; elsewhere a next-state threshold is an error), of the next-state
# ensemble (the paper's Table 2 says 0.1, its code 0.2).
experiment: thresholds
description: reward and next-state ensemble thresholds on WalkerParam
distributions: [WalkerParam]
preset: paper
seeds: [0, 1, 2]
grid:
  method: full
  distill.reward_threshold: {grid_search: [0.05, 0.1, 0.2]}
  distill.next_state_threshold: {grid_search: [0.1, 0.2]}
