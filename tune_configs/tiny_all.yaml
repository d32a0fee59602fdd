# Every run a figure needs (appendix G's included), at the tiny preset, two epochs each (the notebooks' test data).
experiment: tiny_all
description: all methods, ablations, margins and transfer runs on 2 tiny tasks
distributions: [HalfCheetahVel]
preset: tiny
seeds: [0]
set:
  stage2.epochs: 2
grids:
  - method: {grid_search: [full, contextual_bcq, pearl, no_relabelling, no_triplet, neither]}
  - method: full
    distill.margin: {grid_search: [0.0, 4.0, 8.0]}
  - kind: transfer
    method: full
    teachers.reward_ensemble.members: {grid_search: [4, 1]}
  - method: single_task_bcq  # appendix G: the teacher of training task 0 on the test tasks
  - kind: transfer  # ... against SAC trained on each test task (the transfer grid's sac_scratch curves)
    method: single_task_bcq
    transfer.methods: [sac_scratch]
