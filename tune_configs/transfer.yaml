# Figure 13 and appendix C.5: SAC initialised by the multi-task policy vs SAC from scratch vs the
# SAC variant of J.2, with the policy target smoothing rate searched over {0.005, 0.01, 0.1, 0.5}.
experiment: transfer
description: transfer to unseen tasks, learning curves against environment steps
distributions: [AntDir, AntGoal, HumanoidDir-M, HalfCheetahVel, WalkerParam]
preset: paper
seeds: [0, 1, 2]
kind: transfer
grid:
  method: full
  transfer.sac.policy_target_rate: {grid_search: [0.005, 0.01, 0.1, 0.5]}
