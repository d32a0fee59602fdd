# The paper's numbers (../shared/SPEC.md), meant for a GPU box or a cluster.
# tests/test_presets.py checks every number here against SPEC.md. The per-distribution constants
# (Table 9's interactions, SAC and BCQ lengths, Table 2's thresholds) are in mtbrl/envs/spec.py,
# their one place; load_preset puts them under every preset.
# Sized for one GPU (device auto): every stage asks Ray for a share of it where the cluster has
# GPUs, and runs on the CPUs where it has none. Stage 1 then trains all teachers of a
# distribution as one batched model in one Ray task (teachers.tasks_per_worker unset).
defaults:
  device: auto
  env: {contact_forces: zero}  # cfrc_ext as the official runs had it (mujoco-py 2.0: always 0)
  collect:
    num_gpus: 0.25  # four SAC collectors share a GPU (the simulators step on the CPUs)
    random_steps: 10000
    updates_per_step: 1
    horizon: null
    sac:
      policy_hidden: [256, 256]
      q_hidden: [1024, 1024, 1024, 1024, 1024, 1024, 1024]
      lr: 3.0e-4
      tau: 5.0e-3
      gamma: 0.99
      batch_size: 256
      init_alpha: 1.0
      reward_scale: 1.0
  teachers:
    checkpoint_every: 5000
    num_gpus: 1
    bcq:
      actor_hidden: [400, 300]
      critic_hidden: [400, 300]
      vae_hidden: [750, 750]
      lr: 3.0e-4
      batch_size: 100
      gamma: 0.99
      tau: 0.005
      phi: 0.05
      lmbda: 0.75
      n_candidates: 10
      select_best_by_online_return: false
    reward_ensemble: {members: 20, hidden: [128], lr: 3.0e-4, batch_size: 128, steps: 4000, init: rlkit}
    next_state_ensemble:
      members: 20
      hidden: [256, 256, 256, 256, 256, 256]
      lr: 3.0e-4
      batch_size: 128
      steps: 20000
      init: rlkit
  distill:
    latent_dim: 20
    encoder_hidden: [200, 200, 200]
    q_hidden: [1024, 1024, 1024, 1024, 1024, 1024, 1024, 1024, 1024]
    g_hidden: [1024, 1024, 1024, 1024, 1024, 1024, 1024]
    xi_hidden: [1024, 1024, 1024, 1024, 1024, 1024, 1024, 1024]
    lr: 3.0e-4
    batch_size: 128
    context_size: 64
    beta: 0.1
    margin: 2.0
    triplet_anchor: accepted
    kl_reduction: sum
    n_candidates: 10
    nr_contexts: 10
    full_context_size: 128
    precision: fp32
    init: rlkit  # the official rlkit Mlp's initialisation for q_phi and the students
  contextual_bcq:
    critic_hidden: [1024, 1024, 1024, 1024, 1024, 1024, 1024, 1024, 1024]
    vae_hidden: [1024, 1024, 1024, 1024, 1024, 1024, 1024]
    actor_hidden: [1024, 1024, 1024, 1024, 1024, 1024, 1024, 1024]
    context_size: 128
    batch_size: 128  # per task per step: the official in_mdp_batch_size
    vae_trains_encoder: false
  pearl:
    latent_dim: 5
    hidden: [300, 300, 300]
    reward_scale: 5.0  # context_size and kl_weight: per distribution (mtbrl/envs/spec.py)
    batch_size: 256
    lr: 3.0e-4
    gamma: 0.99
    tau: 0.005
    policy_mean_reg: 1.0e-3  # PEARL's SAC: fixed entropy weight 1, these two regularisers
    policy_log_std_reg: 1.0e-3
  stage2:
    epochs: 1000
    steps_per_epoch: 100
    eval_every: 1
    num_workers: 1
    gpus_per_worker: 1
  evaluation:
    episodes: 5
    report_from: 3
    split: test
  transfer:
    imitation_transitions: 10000
    imitation_steps: 10000
    warmup_steps: 10000  # min_num_steps_before_training of the official runs
    eval_every: 1000  # the official transfer curves: one evaluation per 1K env steps, unsmoothed
    num_gpus: 0.25
    sac:
      policy_hidden: [256, 256]
      q_hidden: [1024, 1024, 1024, 1024, 1024, 1024, 1024, 1024, 1024]
      lr: 3.0e-4
      tau: 0.005
      gamma: 0.99
      batch_size: 256
      separate_critic_batches: true
      policy_target_rate: 0.1
