# The tables of docs/benchmarks.md: every stage-2 method on the quickstart preset, 3 seeds.
experiment: quickstart_all
description: full, ablations and baselines on HalfCheetahVel at the quickstart preset
distributions: [HalfCheetahVel]
preset: quickstart
seeds: [0, 1, 2]
grid:
  method: {grid_search: [full, no_relabelling, no_triplet, neither, contextual_bcq, pearl]}
