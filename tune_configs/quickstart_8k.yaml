# Issue 14: the quickstart's three methods with the two changes measured on 2026-12-18 and not yet
# in the quickstart preset (its fresh-clone run, which the README's figures need, is to come):
# reward ensembles of 64-64 at lr 1e-3 for 5K steps (they relabel about 3x more accurately) and
# 8,000 stage-2 steps (at 4,000 the students stand still on 4 of the 10 training tasks). Data
# seeds 0-2 gave full -590.7 / -478.3 / -447.2, neither -894.7 / -837.5 / -573.7, and with z at
# the prior mean -646.2 / -945.1 / -874.7; Contextual BCQ -684.4 / -384.8 on seeds 0-1
# (docs/benchmarks.md, "Stage 2 at 8,000 steps on 3 data seeds"). Trials one at a time on 2
# cores: about 20 min for full, 15 for neither, 40-50 for Contextual BCQ, per data seed.
experiment: quickstart_8k
description: full, neither and Contextual BCQ on HalfCheetahVel, quickstart preset with 64-64 reward ensembles and 8,000 stage-2 steps, data seeds 0-2
distributions: [HalfCheetahVel]
preset: quickstart
seeds: [0]
data_seeds: [0, 1, 2]
set:
  teachers.reward_ensemble.hidden: [64, 64]
  teachers.reward_ensemble.lr: 1.0e-3
  teachers.reward_ensemble.steps: 5000
  stage2.epochs: 80
  stage2.eval_every: 8
grid:
  method: {grid_search: [full, neither, contextual_bcq]}
