"""Unit tests of the task inference maths with hand-made Gaussians, contexts and posteriors."""

from __future__ import annotations

import math

import numpy as np
import torch

from mtbrl.algos.ensembles import PredictionEnsemble, Relabeller
from mtbrl.algos.evaluate import evaluate_task
from mtbrl.algos.triplet import hardest_pair_triplet, mine_hardest, relabelled_triplet
from mtbrl.config import EnsembleConfig
from mtbrl.nets import ContextEncoder, Gaussian, kl_divergence, kl_standard_normal, product_of_gaussians


def g(mean, var):
    return Gaussian(torch.tensor(mean, dtype=torch.float64), torch.tensor(var, dtype=torch.float64))


def test_product_of_gaussians_equals_the_closed_form():
    mean = torch.tensor([[[1.0, -2.0], [3.0, 0.5]]], dtype=torch.float64)  # (1, N=2, d=2)
    var = torch.tensor([[[0.5, 2.0], [1.5, 0.25]]], dtype=torch.float64)
    post = product_of_gaussians(mean, var)
    prec = 1 / var[0, 0] + 1 / var[0, 1]
    expected_var = 1 / prec
    expected_mean = expected_var * (mean[0, 0] / var[0, 0] + mean[0, 1] / var[0, 1])
    torch.testing.assert_close(post.var[0], expected_var)
    torch.testing.assert_close(post.mean[0], expected_mean)


def test_masked_padding_has_no_effect_and_empty_set_is_the_prior():
    torch.manual_seed(0)
    enc = ContextEncoder(5, 3, (16,))
    ctx = torch.randn(4, 5)
    padded = torch.cat([ctx, torch.randn(6, 5) * 100])
    mask = torch.tensor([1, 1, 1, 1, 0, 0, 0, 0, 0, 0], dtype=torch.bool)
    a, b = enc(ctx), enc(padded, mask)
    torch.testing.assert_close(a.mean, b.mean)
    torch.testing.assert_close(a.var, b.var)
    empty = enc(padded, torch.zeros(10, dtype=torch.bool))
    torch.testing.assert_close(empty.mean, torch.zeros(3))
    torch.testing.assert_close(empty.var, torch.ones(3))
    # the empty set also keeps gradients finite
    x = torch.randn(2, 5, requires_grad=True)
    enc(x, torch.zeros(2, dtype=torch.bool)).mean.sum().backward()
    assert torch.isfinite(x.grad).all()


def test_kl_is_zero_for_equal_inputs_and_matches_monte_carlo():
    p, q = g([0.3, -1.0], [0.5, 2.0]), g([1.0, 0.0], [1.0, 0.7])
    assert kl_divergence(p, p).item() == 0.0
    torch.manual_seed(0)
    x = p.mean + p.var.sqrt() * torch.randn(400_000, 2, dtype=torch.float64)

    def log_pdf(dist, x):
        return (-0.5 * ((x - dist.mean) ** 2 / dist.var + dist.var.log() + math.log(2 * math.pi))).sum(-1)

    mc = (log_pdf(p, x) - log_pdf(q, x)).mean().item()
    assert abs(kl_divergence(p, q).item() - mc) < 0.01
    torch.testing.assert_close(kl_standard_normal(p), kl_divergence(p, g([0.0, 0.0], [1.0, 1.0])))


def _triplet_case(anchor_mean, pos_mean, neg_mean, margin=2.0):
    """K=2 tasks, one local task (0), Nc=3; task 1's context relabelled as task 0."""
    d = 1
    var = torch.full((2, 3, d), 0.5)
    own = Gaussian(torch.stack([torch.full((3, d), pos_mean), torch.full((3, d), neg_mean)]), var)
    rel = Gaussian(torch.full((1, 2, 3, d), anchor_mean), torch.full((1, 2, 3, d), 0.5))
    anchors = torch.tensor([[[False, False, False], [True, True, False]]])
    ranks = torch.tensor([[[0, 1, 2], [0, 1, 2]]])
    return relabelled_triplet(own, rel, anchors, ranks, torch.tensor([0]), margin)


def test_triplet_loss_zero_when_anchor_is_far_closer_to_positive():
    assert _triplet_case(0.0, 0.1, 10.0).item() == 0.0


def test_triplet_loss_positive_otherwise_and_exact_value():
    loss = _triplet_case(0.0, 3.0, 0.5, margin=2.0).item()
    # 2 anchor transitions of variance .5 -> anchor N(0, .25); positive from 2 of c_0: N(3, .25);
    # negative: the same 2 transitions of c_1: N(.5, .25); KL = (mu diff)^2 / (2 * .25)
    expected = max(0.0, 9 / 0.5 - 0.25 / 0.5 + 2.0)
    assert abs(loss - expected) < 1e-5


def test_pair_with_nothing_accepted_adds_no_margin():
    own = Gaussian(torch.zeros(3, 2, 1), torch.ones(3, 2, 1))
    rel = Gaussian(torch.zeros(1, 3, 2, 1), torch.ones(1, 3, 2, 1))
    anchors = torch.zeros(1, 3, 2, dtype=torch.bool)  # nothing accepted anywhere
    loss = relabelled_triplet(own, rel, anchors, torch.zeros(1, 3, 2, dtype=torch.long),
                              torch.tensor([0]), 2.0)
    assert loss.item() == 0.0
    anchors[0, 1, 0] = True  # one pair with identical sets: exactly the margin, averaged over 1 pair
    ranks = torch.arange(2).expand(1, 3, 2)
    loss = relabelled_triplet(own, rel, anchors, ranks, torch.tensor([0]), 2.0)
    assert abs(loss.item() - 2.0) < 1e-6


def test_no_relabelling_mines_the_hardest_positive_and_negative():
    # 2 tasks x 3 context posteriors in 1-D, unit variance: KL = (mu_a - mu_b)^2 / 2
    means = torch.tensor([[0.0, 1.0, 3.0], [2.5, 10.0, -4.0]]).unsqueeze(-1)
    post = Gaussian(means, torch.ones(2, 3, 1))
    anchor = Gaussian(means[:, :, None, None], torch.ones(2, 3, 1, 1, 1))
    div = kl_divergence(anchor, Gaussian(means[None, None], torch.ones(1, 1, 2, 3, 1)))
    pos, neg = mine_hardest(div, torch.tensor([0, 1]))
    # anchor (task 0, set 0) at 0: own-task farthest is 3.0 (set 2); other task closest is 2.5 (set 0)
    assert pos[0, 0].item() == 0 * 3 + 2 and neg[0, 0].item() == 1 * 3 + 0
    # anchor (task 0, set 2) at 3: farthest own is 0.0 (set 0); closest other is 2.5
    assert pos[0, 2].item() == 0 and neg[0, 2].item() == 3
    # anchor (task 1, set 0) at 2.5: farthest own is 10 (set 1); closest other is 3.0 (task 0 set 2)
    assert pos[1, 0].item() == 3 + 1 and neg[1, 0].item() == 2
    loss = hardest_pair_triplet(post, torch.tensor([0]), margin=1.0)
    expected = max(0.0, 9 / 2 - 6.25 / 2 + 1.0)  # anchor (0, 0)
    assert abs(loss[0, 0].item() - expected) < 1e-6


def test_relabelled_rewards_are_the_ensemble_mean_and_rejections_exactly_above_threshold():
    torch.manual_seed(0)
    ensembles = [PredictionEnsemble(3, 2, "reward", EnsembleConfig(members=5, hidden=(8,)))
                 for _ in range(2)]
    relabeller = Relabeller(ensembles)
    obs, act, nxt = torch.randn(50, 3), torch.randn(50, 2), torch.randn(50, 3)
    # the threshold is one of the stds the relabeller computes itself (its stacked ensembles):
    # that transition must be rejected (strictly below accepts). Each member ensemble's own
    # mean_std agrees with the stacked one to rounding only, which differs between CPU kernels
    # (an AVX2 CPU put the median's own std an ulp off), so it is compared with a tolerance.
    stacked = relabeller.reward(obs, act)[1][..., 0]
    threshold = stacked.median().item()
    reward, new_next, accepted = relabeller(obs, act, nxt, threshold)
    assert torch.equal(accepted, stacked < threshold) and (stacked == threshold).sum() >= 1
    for i, e in enumerate(ensembles):
        mean, std = e.mean_std(obs, act)
        torch.testing.assert_close(reward[i], mean)
        torch.testing.assert_close(stacked[i], std[:, 0])
    torch.testing.assert_close(new_next[0], nxt)  # rewards only: next states are kept
    assert 0 < accepted.sum() < accepted.numel()


def test_ensemble_std_is_the_unbiased_one_as_the_official_code():
    """torch.std's default (E - 1 in the denominator), in mean_std and in the batched relabeller."""
    torch.manual_seed(0)
    ensembles = [PredictionEnsemble(3, 2, target, EnsembleConfig(members=4, hidden=(8,)))
                 for target in ("reward", "reward", "next_state")]
    obs, act = torch.randn(30, 3), torch.randn(30, 2)
    for e in ensembles:
        with torch.no_grad():
            members = e.predict(obs, act)
        torch.testing.assert_close(e.mean_std(obs, act)[1], members.std(0, unbiased=True))
    stacked = Relabeller(ensembles[:2], [ensembles[2], ensembles[2]])
    torch.testing.assert_close(stacked.reward(obs, act)[1][1], ensembles[1].mean_std(obs, act)[1])
    torch.testing.assert_close(stacked.next_state(obs, act)[1][0], ensembles[2].mean_std(obs, act)[1])


def test_next_state_relabelling_uses_the_ensemble_mean_and_both_thresholds():
    """WalkerParam (Alg. 3 with dynamics): s' relabelled by the next-state ensemble's mean; a
    transition passes only where the reward std and the mean next-state std are both small."""
    torch.manual_seed(1)
    cfg = EnsembleConfig(members=4, hidden=(8,))
    rewards = [PredictionEnsemble(3, 2, "reward", cfg) for _ in range(2)]
    nexts = [PredictionEnsemble(3, 2, "next_state", cfg) for _ in range(2)]
    relabeller = Relabeller(rewards, nexts)
    obs, act, nxt = torch.randn(60, 3), torch.randn(60, 2), torch.randn(60, 3)
    r_std = torch.stack([e.mean_std(obs, act)[1][:, 0] for e in rewards])
    s_std = torch.stack([e.mean_std(obs, act)[1].mean(-1) for e in nexts])
    rt, nt = r_std.quantile(0.7).item(), s_std.quantile(0.5).item()
    reward, new_next, accepted = relabeller(obs, act, nxt, rt, nt)
    for i in range(2):
        torch.testing.assert_close(new_next[i], nexts[i].mean_std(obs, act)[0])
        torch.testing.assert_close(reward[i], rewards[i].mean_std(obs, act)[0])
    assert torch.equal(accepted, (r_std < rt) & (s_std < nt))
    only_reward = (r_std < rt) & ~(s_std < nt)
    assert only_reward.any() and not accepted[only_reward].any()  # the dynamics test rejects some


class RecordingPolicy:
    """Stub policy: records the posterior it was given per episode and acts with zeros."""

    def __init__(self, act_dim):
        self.act_dim, self.seen = act_dim, []
        self.encoder = ContextEncoder(2 * 20 + 6 + 1, 2, (8,))

    def infer(self, context):
        posterior = self.encoder.prior() if context.shape[0] == 0 else self.encoder(context)
        self.seen.append((context.shape[0], posterior))
        return posterior

    def act(self, obs, z):
        return np.zeros(self.act_dim, np.float32)


def test_evaluation_follows_alg5():
    from mtbrl.envs import make_env

    env = make_env("HalfCheetahVel", task=1.0, horizon=10)
    policy = RecordingPolicy(6)
    out = evaluate_task(policy, env, episodes=5, report_from=3, seed=0)
    sizes = [n for n, _ in policy.seen]
    assert sizes == [0, 10, 20, 30, 40]  # prior first, then every transition collected so far
    first = policy.seen[0][1]
    torch.testing.assert_close(first.mean, torch.zeros(2))
    torch.testing.assert_close(first.var, torch.ones(2))
    assert not torch.allclose(policy.seen[2][1].var, torch.ones(2))
    assert len(out.episode_returns) == 5
    assert out.reported_return == np.mean(out.episode_returns[2:])
