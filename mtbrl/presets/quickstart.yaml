# One distribution end to end on 2 CPU cores. UmazeGoal-M (`make quickstart`): 36.6 min from a
# clean clone of be3b935 on an AVX2-only EPYC, uninterrupted (12.7 of stages 0-1, 23.6 of the
# three 4,000-step stage-2 trials), and 29.6 min earlier on an AMX Xeon (README). HalfCheetahVel:
# 17 min of stages 0-1 with the cores to itself; its trials one at a time took 106.7 min in all
# from a clean clone of ed22585 while other runs shared the cores. Sizes were measured on this
# 2-core machine: see docs/benchmarks.md.
defaults:
  collect:
    # 60K SAC steps, all kept (HalfCheetahVel's Table 9 size): at 40K half of each buffer is the
    # SAC still learning, a quarter of it upside down, and the slow tasks' teachers turned over
    # (docs/benchmarks.md, teacher sizing search)
    interactions: 60000
    sac_steps: 60000
    random_steps: 2000
    tasks_per_worker: 5  # 5 SACs batched into one model per Ray task: 3x faster here
    sac: {policy_hidden: [64, 64], q_hidden: [64, 64], batch_size: 128, lr: 1.0e-3}
  teachers:
    checkpoint_every: 2000
    tasks_per_worker: 5
    bcq:
      # lr 1e-3 (the reference implementation's; the paper's 3e-4 is the config default): on one
      # data seed the 10 teachers' mean return went from -782 to -589; on the 60K data, 30K steps
      # bring them from -424 (10K) to -310, about 110 below their SAC's -198 (docs/benchmarks.md).
      # Wider networks were worth nothing measurable.
      lr: 1.0e-3
      actor_hidden: [64, 64]
      critic_hidden: [64, 64]
      vae_hidden: [128, 128]
      steps: 30000
      eval_every: 2000
    reward_ensemble: {members: 10, hidden: [64], steps: 2000}
    next_state_ensemble: {members: 20, hidden: [128, 128, 128], steps: 4000}
  distill:
    # G_D must match the teachers' decoders closely before the policy runs, and must use z:
    # 512-wide, lr 3e-3 and the KL averaged over tasks (a less squeezed z); 128-wide, lr 3e-4 and
    # the KL summed stand still (docs/benchmarks.md).
    lr: 3.0e-3
    kl_reduction: mean
    # states standardised by the data's statistics (not the official code): the 60K data's
    # teachers' decoders are harder to fit, and raw states left G_D at 0.061 after 2,000 steps
    standardise: true
    latent_dim: 8
    encoder_hidden: [64, 64, 64]
    q_hidden: [128, 128, 128]
    g_hidden: [512, 512, 512]
    xi_hidden: [128, 128, 128]
  contextual_bcq:  # sized as Q_D, G_D and xi_D (SPEC.md, Baselines), the same inputs
    standardise: true
    critic_hidden: [128, 128, 128]
    vae_hidden: [512, 512, 512]
    actor_hidden: [128, 128, 128]
    batch_size: 128  # per task per step (the official in_mdp_batch_size)
    # the VAE under bf16 autocast where the CPU (AMX, AVX512-BF16) or GPU multiplies bf16 natively:
    # 2.11x per step on an AMX Xeon, with the same learning curve as fp32 (10 evaluations within
    # noise of each other, final -536.4 vs -481.4); an AVX2-only CPU emulates bf16 34x slower than
    # fp32, so there it stays fp32 (docs/benchmarks.md, "Contextual BCQ's VAE in bf16")
    vae_precision: auto
  pearl: {latent_dim: 5, hidden: [128, 128, 128], standardise: true}  # the same inputs
  # 4,000 steps: at 2,000 G_D (standardised) is at 0.026 per dimension and the students stand
  # where their teachers run; at 4,000 they run as the teachers do on training tasks
  # (bench/student_parts.py in docs/benchmarks.md). A learning curve of 10 points: every 4th epoch
  # episode 2 of 2 on the 8 test tasks (the context of episode 1 already inferring the task),
  # the full protocol after the last epoch.
  stage2: {epochs: 40, steps_per_epoch: 100, eval_every: 4}
  evaluation: {episodes: 5, report_from: 3, intermediate_episodes: 2, intermediate_report_from: 2}
  transfer:
    imitation_transitions: 5000
    imitation_steps: 2000
    env_steps: 10000
    warmup_steps: 1000
    eval_every: 2000
    max_tasks: 2
    sac:
      policy_hidden: [64, 64]
      q_hidden: [128, 128, 128]
      batch_size: 128
      separate_critic_batches: true
      policy_target_rate: 0.1
# Per distribution, only scale; the lengths above are capped at each distribution's own
# (mtbrl.config.CAPPED: UmazeGoal-M keeps its 30K transitions), and a length set
# here is below the distribution's own (tests/test_presets.py).
distributions:
  # 348-dimensional states: a 5-task SAC step costs 14 ms and a 5-teacher BCQ step 46 ms here
  # (docs/benchmarks.md, "Stages 0-1 per distribution"), 2.3x and 4x HalfCheetahVel's: 40K SAC
  # steps and 10K BCQ steps keep stages 0-1 near 18 minutes
  HumanoidDir-M: &humanoid
    collect: {interactions: 40000, sac_steps: 40000}
    teachers: {bcq: {steps: 10000}}
  HumanoidDir: *humanoid
  UmazeGoal-M:
    # its data is the first 30K transitions of the SAC run, and the SAC steps after them change
    # nothing in it (the same arrays, checked): 30K steps, not 60K, save 3.5 min of stage 0, and
    # the final SAC return is the policy's that collected the end of the data
    collect: {sac_steps: 30000}
  WalkerParam:
    n_train_tasks: 10  # of its 30: the same ten-task stage 0-1 as the other distributions
