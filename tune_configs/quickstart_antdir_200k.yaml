# Issue 15: AntDir at the quickstart preset with its Table 9 data size. At 60K SAC steps its SACs
# end at 63.7, below standing still (202.0), and every stage-2 method sits between the two
# (docs/benchmarks.md, "Every distribution end to end"). Here the SACs run 200K steps and the
# whole buffer is the data: Table 9's 200K interactions per task (the official SAC ran 600K and
# kept the first 200K). The rest is the quickstart preset (30K BCQ steps, 4,000 stage-2 steps).
# About 50 min of stage 0 on 2 AVX2 EPYC cores (two Ray tasks of 5 batched SACs), then stage 1
# and the three trials as in `make quickstart`.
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
