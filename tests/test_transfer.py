"""Alg. 8-9 contract tests on tiny networks and a real HalfCheetahVel task: both critics start as
Q_D(., ., z), the maximum-likelihood fit of the collected actions improves, and the three transfer
methods share one environment-step axis."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from mtbrl.algos.evaluate import FixedZPolicy, PriorMeanPolicy
from mtbrl.algos.online import ReplayBuffer
from mtbrl.algos.policy import Students
from mtbrl.algos.transfer import METHODS, collect_with_policy, imitate, make_agent, transfer_run
from mtbrl.config import DistillConfig, SACConfig, TransferConfig
from mtbrl.envs import make_env

from learning import SEED, check

OBS, ACT, LATENT = 5, 2, 3
Q_HIDDEN = (32, 32)


def students(obs_dim=OBS, act_dim=ACT) -> Students:
    torch.manual_seed(SEED)
    cfg = DistillConfig(latent_dim=LATENT, encoder_hidden=(16,), q_hidden=Q_HIDDEN, g_hidden=(16,),
                        xi_hidden=(16,))
    return Students(obs_dim, act_dim, 1.0, cfg)


def tiny_transfer(**kw) -> TransferConfig:
    sac = SACConfig(policy_hidden=(16,), q_hidden=Q_HIDDEN, batch_size=16,
                    separate_critic_batches=True, policy_target_rate=0.1)
    return dataclasses.replace(TransferConfig(imitation_transitions=60, imitation_steps=20,
                                              env_steps=60, eval_every=30, warmup_steps=20,
                                              sac=sac), **kw)


def test_mbml_init_starts_both_critics_and_targets_from_q_d():
    s = students()
    z = torch.randn(LATENT)
    agent = make_agent("mbml_init", OBS, ACT, 1.0, tiny_transfer(), Q_HIDDEN, s, z)
    obs, act = torch.randn(1, 8, OBS), torch.rand(1, 8, ACT) * 2 - 1
    expected = s.q(obs[0], act[0], z.expand(8, -1))
    with torch.no_grad():
        for net in (agent.critic, agent.critic_target):
            q = agent._q(net, obs, act)  # (1 member, 2 critics, 8, 1)
            for twin in range(2):
                torch.testing.assert_close(q[0, twin], expected, rtol=1e-5, atol=1e-6)
    scratch = make_agent("sac_scratch", OBS, ACT, 1.0, tiny_transfer(), Q_HIDDEN)
    assert not scratch.cfg.separate_critic_batches and scratch.policy_target is None
    variant = make_agent("sac_variant", OBS, ACT, 1.0, tiny_transfer(), Q_HIDDEN)
    assert variant.cfg.separate_critic_batches and variant.policy_target is not None
    with pytest.raises(ValueError, match="transfer method must be one of"):
        make_agent("bc", OBS, ACT, 1.0, tiny_transfer(), Q_HIDDEN)


@pytest.mark.learning
def test_imitation_fits_the_collected_actions_and_sets_the_target_policy():
    env = make_env("HalfCheetahVel", horizon=20)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    s = students(obs_dim, act_dim)
    obs, actions, z = collect_with_policy(s, env, 50, seed=SEED)
    assert obs.shape == (50, obs_dim) and actions.shape == (50, act_dim) and z.shape == (LATENT,)
    agent = make_agent("mbml_init", obs_dim, act_dim, 1.0, tiny_transfer(), Q_HIDDEN, s, z)
    curve = imitate(agent, obs, actions, 200, 32, torch.Generator().manual_seed(SEED))
    # the NLL falls by more than 0.5 nats from the first 20 steps to the last 20
    check("imitation: 0.5 nats / NLL drop", 0.5, np.mean(curve[:20]) - np.mean(curve[-20:]))
    for p, q in zip(agent.policy.parameters(), agent.policy_target.parameters()):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_three_methods_share_one_environment_step_axis():
    env = make_env("HalfCheetahVel", horizon=20)
    s = students(env.observation_space.shape[0], env.action_space.shape[0])
    runs = {m: transfer_run(m, env, tiny_transfer(), Q_HIDDEN, seed=0, students=s,
                            eval_env=make_env("HalfCheetahVel", horizon=20)) for m in METHODS}
    axes = {m: r["env_steps"] for m, r in runs.items()}
    assert all(axis == [0, 30, 60] for axis in axes.values()), axes
    assert all(len(r["returns"]) == 3 and np.all(np.isfinite(r["returns"])) for r in runs.values())
    assert runs["mbml_init"]["pre_training_env_steps"] == 60
    assert runs["sac_scratch"]["pre_training_env_steps"] == 0
    assert np.isfinite(runs["mbml_init"]["imitation_nll"])


def test_prior_mean_policy_ignores_the_context():
    s = students()
    policy = PriorMeanPolicy(s)
    context = torch.randn(30, 2 * OBS + ACT + 1)
    assert not torch.allclose(s.infer(context).mean, torch.zeros(LATENT))
    z = policy.infer(context)
    torch.testing.assert_close(z.mean, torch.zeros(LATENT), rtol=0, atol=0)
    torch.manual_seed(3)
    a = policy.act(np.zeros(OBS, np.float32), z.mean)
    torch.manual_seed(3)
    b = s.act(np.zeros(OBS, np.float32), torch.zeros(LATENT))
    np.testing.assert_array_equal(a, b)


def test_fixed_z_policies_play_each_task_at_their_own_z(ray_session, tiny_cfg):
    """`start_evaluation` with one policy per task (bench/test_task_z.py's z at each test task's
    own posterior): each task plays as its own policy alone would, through Ray as in process."""
    from mtbrl.errors import ConfigError
    from mtbrl.pipeline.stage2 import start_evaluation

    s = students(20, 6)  # HalfCheetahVel's shapes
    za, zb = torch.full((LATENT,), 1.5), torch.full((LATENT,), -1.5)
    a, b = FixedZPolicy(s, za), FixedZPolicy(s, zb)
    posterior = a.infer(torch.randn(30, 2 * 20 + 6 + 1))
    torch.testing.assert_close(posterior.mean.reshape(-1), za, rtol=0, atol=0)
    assert not posterior.var.any()
    mixed = start_evaluation([a, b], tiny_cfg, seed=7).result()
    alone = [start_evaluation(p, tiny_cfg, seed=7, cpus=None).result() for p in (a, b)]
    assert mixed[0].episode_returns == alone[0][0].episode_returns
    assert mixed[1].episode_returns == alone[1][1].episode_returns
    assert alone[0][1].episode_returns != alone[1][1].episode_returns  # z changes the play
    with pytest.raises(ConfigError, match="expected one per task"):
        start_evaluation([a], tiny_cfg, seed=7, cpus=None)


@pytest.mark.parametrize("method", METHODS)
def test_evaluations_leave_the_training_interaction_alone(method):
    """Evaluating (every 10 steps, episodes of 7 steps) does not touch the training episodes:
    the replay buffer equals that of the same run evaluated only before it starts."""
    horizon, cfg = 20, tiny_transfer(env_steps=40, eval_every=10)
    s = students(*_dims(horizon))
    buffers = []
    for every in (10, 10**9):
        env, eval_env = make_env("HalfCheetahVel", horizon=horizon), make_env("HalfCheetahVel", horizon=7)
        buffer = ReplayBuffer(cfg.env_steps, *_dims(horizon))
        run = transfer_run(method, env, dataclasses.replace(cfg, eval_every=every), Q_HIDDEN,
                           seed=0, students=s, eval_env=eval_env, buffer=buffer)
        assert len(run["env_steps"]) == (5 if every == 10 else 1)
        buffers.append(buffer.arrays())
    for name, column in buffers[0].items():
        np.testing.assert_array_equal(column, buffers[1][name], err_msg=name)


def _dims(horizon: int) -> tuple[int, int]:
    env = make_env("HalfCheetahVel", horizon=horizon)
    return env.observation_space.shape[0], env.action_space.shape[0]


@pytest.mark.parametrize("method", METHODS)
def test_no_gradient_step_before_the_warm_up(method, monkeypatch):
    """transfer.warmup_steps transitions of the acting policy come before the first update
    (the official min_num_steps_before_training), then one update per env step."""
    from mtbrl.algos.sac import SAC

    cfg = tiny_transfer(env_steps=40, warmup_steps=25)
    obs_dim, act_dim = _dims(20)
    buffer, sizes = ReplayBuffer(cfg.env_steps, obs_dim, act_dim), []
    update = SAC.update

    def counted(self, *args, **kw):
        sizes.append(buffer.size)
        return update(self, *args, **kw)

    monkeypatch.setattr(SAC, "update", counted)
    transfer_run(method, make_env("HalfCheetahVel", horizon=20), cfg, Q_HIDDEN, seed=0,
                 students=students(obs_dim, act_dim), eval_env=make_env("HalfCheetahVel", horizon=20),
                 buffer=buffer)
    assert sizes == list(range(25, 41)), sizes


def test_imitation_maximises_the_gaussian_likelihood_of_the_raw_actions():
    """Alg. 8 line 5 (the official train_to_imitate): the loss is -log N(a; mu_s, Sigma_s) of
    the stored action under the pre-tanh Gaussian, finite and moderate where the multi-task
    policy's actions sit at +-max_action (no atanh of them)."""
    torch.manual_seed(SEED)
    agent = make_agent("sac_scratch", OBS, ACT, 1.0, tiny_transfer(), Q_HIDDEN)
    obs = torch.randn(40, OBS)
    actions = (torch.rand(40, ACT) * 2 - 1).clamp(-0.9, 0.9)
    actions[::2, 0] = 1.0  # saturated, as the multi-task policy's often are
    index = torch.randint(40, (16,), generator=torch.Generator().manual_seed(SEED))
    with torch.no_grad():
        mean, std = agent.policy.gaussian(obs[index])
        expected = -torch.distributions.Normal(mean[0], std[0]).log_prob(actions[index]).sum(-1).mean()
    curve = imitate(agent, obs, actions, 1, 16, torch.Generator().manual_seed(SEED))
    assert curve[0] == pytest.approx(expected.item(), rel=1e-5)
