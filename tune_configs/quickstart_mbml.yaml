# The 3-seed table of docs/benchmarks.md for the full model and its three ablations on the
# quickstart preset (quickstart_all.yaml adds the two baselines).
experiment: quickstart_mbml
description: full, no_relabelling, no_triplet and neither on HalfCheetahVel at the quickstart preset
distributions: [HalfCheetahVel]
preset: quickstart
seeds: [0, 1, 2]
grid:
  method: {grid_search: [full, no_relabelling, no_triplet, neither]}
