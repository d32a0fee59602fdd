# Issue 15: AntDir at the quickstart preset with its Table 9 data size. At 60K SAC steps its SACs
# end at 63.7, below standing still (202.0), and every stage-2 method sits between the two
# (docs/benchmarks.md, "Every distribution end to end"). Here the SACs run 200K steps and the
# whole buffer is the data: Table 9's 200K interactions per task (the official SAC ran 600K and
# kept the first 200K). The rest is the quickstart preset (30K BCQ steps, 4,000 stage-2 steps).
# Measured on 2 AVX2 EPYC cores, 2026-12-21: 108.8 min in all; stage 0 57 min (two Ray tasks
# of 5 batched SACs), stage 1 16.9, then the three trials as in `make quickstart`
# (docs/benchmarks.md, "AntDir with Table 9's data size").
experiment: quickstart_antdir_200k
description: AntDir end to end on the quickstart preset with 200K SAC steps, all kept (Table 9)
distributions: [AntDir]
preset: quickstart
seeds: [0]
set:
  collect.sac_steps: 200000
  collect.interactions: 200000
children_per_trial: 0
cpus_per_worker: {contextual_bcq: 2}
grid:
  method: {grid_search: [full, neither, contextual_bcq]}
