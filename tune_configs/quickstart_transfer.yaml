# docs/benchmarks.md's transfer table: figure 13 at the quickstart preset, 3 seeds. SAC initialised
# by the full model vs SAC from scratch vs the SAC variant (J.2) on the first 2 test tasks,
# 10,000 env steps each (quickstart preset), evaluated every 2,000.
experiment: quickstart_transfer
description: transfer to 2 unseen HalfCheetahVel tasks at the quickstart preset
distributions: [HalfCheetahVel]
preset: quickstart
seeds: [0, 1, 2]
kind: transfer
grid:
  method: full
