# The test suite's sweep: 2 tasks, a few steps, a 2x2 grid, one seed.
experiment: tiny
description: smoke test of the sweep machinery (2 methods x 2 margins)
distributions: [HalfCheetahVel]
preset: tiny
seeds: [0]
grid:
  method: {grid_search: [full, neither]}
  distill.margin: {grid_search: [0.0, 2.0]}
