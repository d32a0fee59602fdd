# Appendix G: does a distribution need task inference at all? On HumanoidDir (the original task,
# control weight 0.25) one training task's BCQ teacher, run on the unseen tasks as it is (no z),
# scored 993 +- 33 against 988 +- 19 for SAC trained on each unseen task. The first grid evaluates
# the teacher of training task 0 on the test tasks; the second trains SAC from scratch on each test
# task (a transfer trial of that teacher with only the `sac_scratch` method: nothing is imitated).
experiment: single_task_bcq
description: one training task's BCQ teacher on the unseen tasks vs SAC trained per unseen task
distributions: [HumanoidDir]
preset: paper
seeds: [0, 1, 2]
grids:
  - method: single_task_bcq
    stage2.single_task_index: 0
  - kind: transfer
    method: single_task_bcq
    stage2.single_task_index: 0
    transfer.methods: [sac_scratch]
