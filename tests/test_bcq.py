"""Contract tests of BCQ and the batched ensembles on tiny tensors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mtbrl.algos.bcq import BCQ
from mtbrl.algos.ensembles import EnsembleTrainer, PredictionEnsemble
from mtbrl.config import BCQConfig, EnsembleConfig
from mtbrl.data import TaskBatch, Transitions
from mtbrl.nets import MLP, EnsembleMLP

from learning import SEED, check

CFG = BCQConfig(actor_hidden=(32, 32), critic_hidden=(32, 32), vae_hidden=(64, 64), lr=1e-3,
                batch_size=64)


def fixed_batch(n=64, obs_dim=3, act_dim=2, seed=0, terminal=0.0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, obs_dim, generator=g)
    return Transitions(obs, torch.rand(n, act_dim, generator=g) * 2 - 1,
                       torch.randn(n, 1, generator=g), torch.randn(n, obs_dim, generator=g),
                       torch.full((n, 1), terminal))


@pytest.mark.learning
def test_update_reduces_critic_loss_on_a_fixed_batch():
    torch.manual_seed(SEED)
    agent = BCQ(3, 2, 1.0, CFG)
    batch = fixed_batch(seed=SEED)
    first = agent.update(batch)["critic_loss"]
    for _ in range(300):
        last = agent.update(batch)["critic_loss"]
    assert np.isfinite(last)
    check("BCQ critic loss after 300 updates", last, 0.5 * first)


def test_target_uses_one_minus_terminal():
    torch.manual_seed(0)
    agent = BCQ(3, 2, 1.0, CFG)
    batch = fixed_batch(terminal=1.0)
    y = agent.td_target(batch.reward, batch.next_obs, batch.terminal)
    torch.testing.assert_close(y[0], batch.reward)  # no bootstrap through a true termination
    alive = fixed_batch(terminal=0.0)
    assert not torch.allclose(agent.td_target(alive.reward, alive.next_obs, alive.terminal)[0],
                              alive.reward)


def test_perturbation_stays_within_phi_max_action():
    torch.manual_seed(0)
    agent = BCQ(3, 2, 2.0, BCQConfig(actor_hidden=(16,), phi=0.05))
    with torch.no_grad():
        for p in agent.actor.parameters():
            p.mul_(50.0)  # saturate the tanh on purpose
        a = torch.rand(500, 2) * 3.0 - 1.5
        moved = agent.actor(torch.randn(500, 3), a)
    assert (moved - a).abs().max() <= 0.05 * 2.0 + 1e-6
    assert moved.abs().max() <= 2.0


@pytest.mark.learning
def test_vae_reconstructs_a_one_dimensional_action_manifold():
    """Actions lie on the curve a = (sin t, cos t) with t = s; samples must land near it."""
    torch.manual_seed(SEED)
    agent = BCQ(1, 2, 1.0, BCQConfig(vae_hidden=(64, 64), lr=3e-3))
    for _ in range(3000):  # 1500 steps reached 0.092 of the 0.1 bound on seed 1
        s = torch.rand(128, 1) * 2 - 1
        a = torch.cat([torch.sin(s), torch.cos(s)], dim=1) * 0.9
        loss = agent.vae.loss(s, a)
        agent.vae_opt.zero_grad()
        loss.backward()
        agent.vae_opt.step()
    s = torch.rand(256, 1) * 2 - 1
    with torch.no_grad():
        sample = agent.vae.sample(s)
    truth = torch.cat([torch.sin(s), torch.cos(s)], dim=1) * 0.9
    err = (sample - truth).norm(dim=1).mean().item()
    random_err = (torch.rand(256, 2) * 2 - 1 - truth).norm(dim=1).mean().item()
    check("VAE sample distance to the manifold", err, min(0.1, 0.1 * random_err))


def test_save_load_gives_the_same_actions(tmp_path):
    torch.manual_seed(0)
    agent = BCQ(3, 2, 1.0, CFG)
    for _ in range(20):
        agent.update(fixed_batch())
    torch.save(agent.state_dict(), tmp_path / "bcq.pt")
    clone = BCQ(3, 2, 1.0, CFG)
    clone.load_state_dict(torch.load(tmp_path / "bcq.pt"))
    obs = np.array([0.1, -0.2, 0.3])
    torch.manual_seed(7)
    a1 = agent.act(obs)
    torch.manual_seed(7)
    a2 = clone.act(obs)
    np.testing.assert_array_equal(a1, a2)
    assert clone.steps == agent.steps == 20
    # the optimiser state came along: one more identical update keeps them identical
    torch.manual_seed(3)
    agent.update(fixed_batch(seed=5))
    torch.manual_seed(3)
    clone.update(fixed_batch(seed=5))
    for p, q in zip(agent.critic.parameters(), clone.critic.parameters()):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_batched_ensemble_equals_separate_mlps():
    torch.manual_seed(0)
    mlps = [MLP(5, [16, 16], 3) for _ in range(4)]
    ens = EnsembleMLP.stack(mlps)
    x = torch.randn(10, 5)
    out = ens(x)
    assert out.shape == (4, 10, 3)
    for i, m in enumerate(mlps):
        torch.testing.assert_close(out[i], m(x))
        torch.testing.assert_close(ens.member(i)(x), m(x))
    per_member = torch.randn(4, 10, 5)
    for i, m in enumerate(mlps):
        torch.testing.assert_close(ens(per_member)[i], m(per_member[i]))


@pytest.mark.learning
def test_reward_ensemble_is_confident_on_data_and_uncertain_far_away():
    torch.manual_seed(SEED)
    n = 2000
    obs = torch.rand(n, 3) * 2 - 1
    action = torch.rand(n, 2) * 2 - 1
    reward = (obs.sum(1, keepdim=True) - action[:, :1] ** 2)
    batch = TaskBatch(obs.numpy(), action.numpy(), reward.numpy(), obs.numpy(), np.zeros(n))
    cfg = EnsembleConfig(members=8, hidden=(64,), lr=3e-3, batch_size=128, steps=800)
    model = PredictionEnsemble(3, 2, "reward", cfg)
    trainer = EnsembleTrainer(model, batch)
    gen = torch.Generator().manual_seed(SEED)
    losses = [trainer.update(gen)["loss"] for _ in range(cfg.steps)]
    check("reward ensemble loss, last 50 steps", np.mean(losses[-50:]), 0.1 * np.mean(losses[:10]))
    mean, std = model.mean_std(obs[:200], action[:200])
    assert mean.shape == (200, 1) and std.shape == (200, 1)
    check("reward ensemble mean error on data", (mean - reward[:200]).abs().mean().item(), 0.1)
    far_mean, far_std = model.mean_std(obs[:200] * 8, action[:200] * 8)
    check("reward ensemble std on data / std far away", 5 * std.mean().item(), far_std.mean().item())


def test_one_member_ensemble_has_zero_std():
    model = PredictionEnsemble(3, 2, "reward", EnsembleConfig(members=1, hidden=(8,)))
    _, std = model.mean_std(torch.randn(4, 3), torch.randn(4, 2))
    assert torch.all(std == 0)


@pytest.mark.learning
def test_next_state_ensemble_predicts_states():
    torch.manual_seed(SEED)
    n = 1000
    obs = np.random.default_rng(SEED).normal(size=(n, 3)).astype(np.float32)
    act = np.random.default_rng(SEED + 1).uniform(-1, 1, (n, 2)).astype(np.float32)
    nxt = obs + 0.1 * np.concatenate([act, act[:, :1]], 1)
    batch = TaskBatch(obs, act, np.zeros(n), nxt, np.zeros(n))
    model = PredictionEnsemble(3, 2, "next_state", EnsembleConfig(members=4, hidden=(64, 64),
                                                                   lr=3e-3, steps=400))
    trainer = EnsembleTrainer(model, batch)
    for _ in range(400):
        trainer.update()
    mean, std = model.mean_std(torch.from_numpy(obs[:50]), torch.from_numpy(act[:50]))
    assert mean.shape == (50, 3) and std.shape == (50, 3)
    check("next-state ensemble mean error", (mean - torch.from_numpy(nxt[:50])).abs().mean().item(), 0.02)


def test_bad_target_name():
    with pytest.raises(ValueError, match="target must be"):
        PredictionEnsemble(3, 2, "value", EnsembleConfig())


def test_a_batched_group_computes_what_lone_teachers_compute():
    """Members of one batched BCQ equal lone BCQs holding their weights (the grouping is exact)."""
    torch.manual_seed(0)
    group = BCQ(3, 2, 1.0, CFG, members=3)
    lones = []
    for m in range(3):
        lone = BCQ(3, 2, 1.0, CFG)
        lone.load_state_dict(group.member_state(m))
        lones.append(lone)
    b = fixed_batch()
    cond, act = b.obs, b.action
    q_group = group.q1(cond.expand(3, -1, -1), act.expand(3, -1, -1))
    for m, lone in enumerate(lones):
        torch.testing.assert_close(q_group[m], lone.q1(cond, act)[0])
        torch.testing.assert_close(group.actor(cond.expand(3, -1, -1), act.expand(3, -1, -1))[m],
                                   lone.actor(cond, act)[0])
    # the summed loss gives each member the gradient it would get alone
    torch.manual_seed(5)
    loss = group.vae.loss(cond.expand(3, -1, -1), act.expand(3, -1, -1))
    loss.backward()
    for m, lone in enumerate(lones):
        torch.manual_seed(5)
        noise = torch.randn(3, 64, 4)[m]  # the group's noise for member m
        mean, std = lone.vae.encode(cond, act)
        recon = lone.vae.decode(cond, mean + std * noise)
        kl = -0.5 * (1 + std.square().log() - mean.square() - std.square())
        ((recon - act).square().mean() + 0.5 * kl.mean()).backward()
        g_group = group.vae.encoder.layers[0].weight.grad[m]
        torch.testing.assert_close(g_group, lone.vae.encoder.layers[0].weight.grad[0])
