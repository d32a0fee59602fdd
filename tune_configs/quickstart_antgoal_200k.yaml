# Issue 15: AntGoal at the quickstart preset with 200K SAC steps, all kept. At 60K SAC steps its
# SACs end at -469.8, 26 above standing still (-495.8), and stage 2 separates the methods only by
# tens (docs/benchmarks.md, "Every distribution end to end"). AntDir's data came alive at 200K
# ("AntDir with Table 9's data size"), so this runs AntGoal the same way. Table 9 gives AntGoal
# 300K interactions per task (the official SAC ran 600K steps); 200K is what fits a 3-hour
# session here with stage 2 after it. The rest is the quickstart preset (30K BCQ steps, 4,000
# stage-2 steps). Measured on the 2-core EPYC, 2026-12-22: 85.1 min for the command (stage 0
# 42.5, stage 1 about 14, stage 2 29; docs/benchmarks.md, "AntGoal with 200K SAC steps").
experiment: quickstart_antgoal_200k
description: AntGoal end to end on the quickstart preset with 200K SAC steps, all kept
distributions: [AntGoal]
preset: quickstart
seeds: [0]
set:
  collect.sac_steps: 200000
  collect.interactions: 200000
children_per_trial: 0
cpus_per_worker: {contextual_bcq: 2}
grid:
  method: {grid_search: [full, neither, contextual_bcq]}
