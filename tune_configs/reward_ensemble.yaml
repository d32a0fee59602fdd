# Figure 12 (appendix I.2): SAC initialised from a model trained with 20 reward networks vs one
# (a one-member ensemble has no std and accepts every transition).
experiment: reward_ensemble
description: transfer from the full model trained with and without the reward ensemble
distributions: [HumanoidDir-M]
preset: paper
seeds: [0, 1, 2]
kind: transfer
grid:
  method: full
  teachers.reward_ensemble.members: {grid_search: [20, 1]}
