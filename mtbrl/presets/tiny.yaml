# Seconds per stage: the test suite's preset. Small nets, a few hundred steps, short episodes.
defaults:
  n_train_tasks: 2
  collect:
    interactions: 600
    sac_steps: 600
    random_steps: 200
    horizon: 100
    sac: {policy_hidden: [32, 32], q_hidden: [32, 32], batch_size: 64, lr: 1.0e-3}
  teachers:
    checkpoint_every: 100
    bcq:
      actor_hidden: [32, 32]
      critic_hidden: [32, 32]
      vae_hidden: [64, 64]
      batch_size: 64
      steps: 200
      eval_every: 100
    reward_ensemble: {members: 4, hidden: [32], batch_size: 64, steps: 200}
    next_state_ensemble: {members: 4, hidden: [32, 32], batch_size: 64, steps: 200}
  distill:
    latent_dim: 4
    encoder_hidden: [32, 32]
    q_hidden: [64, 64]
    g_hidden: [64, 64]
    xi_hidden: [64, 64]
    batch_size: 32
    context_size: 16
    full_context_size: 32
    nr_contexts: 3
  contextual_bcq:
    critic_hidden: [64, 64]
    vae_hidden: [64, 64]
    actor_hidden: [64, 64]
    context_size: 32
    batch_size: 64
  pearl: {latent_dim: 3, hidden: [32, 32], context_size: 32, batch_size: 32}
  stage2: {epochs: 2, steps_per_epoch: 10, eval_every: 1}
  evaluation: {episodes: 3, report_from: 2, horizon: 30, max_tasks: 2}
  transfer:
    imitation_transitions: 200
    imitation_steps: 50
    env_steps: 300
    warmup_steps: 50
    eval_every: 100
    eval_episodes: 1
    max_tasks: 1
    sac:
      policy_hidden: [32, 32]
      q_hidden: [64, 64]
      batch_size: 32
      separate_critic_batches: true
      policy_target_rate: 0.1
