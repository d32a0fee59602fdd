"""The metric-learning losses: Eq. 13 on relabelled sets, and the hardest-pair mining of the
"no transition relabelling" ablation (SPEC.md, Stage 2). d(p, q) = KL(p || q) in closed form, as
the paper and the official code; `DISTANCES` holds it and the one alternative offered, `FORMS`
the hinge of Eq. 13 and the one alternative to it."""

from __future__ import annotations

from collections.abc import Callable

import torch

from mtbrl.nets import Gaussian, kl_divergence, product_of_gaussians


def mean_distance(p: Gaussian, q: Gaussian) -> torch.Tensor:
    """0.5 ||mu_p - mu_q||^2: the KL between the two posteriors at unit variance, blind to their
    variances (not the paper's). Under the KL a margin can be met by sharpening one axis, since
    the KL grows as 1/var along the axis where the means differ; here only moving the means,
    which Eq. 14's prior term resists, meets it (docs/benchmarks.md, HalfCheetahVel's codes)."""
    return 0.5 * (p.mean - q.mean).square().sum(-1)


Distance = Callable[[Gaussian, Gaussian], torch.Tensor]
# distill.triplet_distance (config.TripletDistance) -> d(p, q) of Eq. 13 and of the mining
DISTANCES: dict[str, Distance] = {"kl": kl_divergence, "mean": mean_distance}


def hinge(d_pos: torch.Tensor, d_neg: torch.Tensor, margin: float) -> torch.Tensor:
    """Eq. 13's [d(a, p) - d(a, n) + m]_+ (the paper and code)."""
    return torch.relu(d_pos - d_neg + margin)


def pull(d_pos: torch.Tensor, d_neg: torch.Tensor, margin: float) -> torch.Tensor:
    """d(a, p) alone, without the negative or the margin (not the paper's): batch j relabelled
    as task i is pulled onto task i's posterior whether or not it is already nearer to it than
    to batch j's, so a code of batch j in z is penalised on every pair (docs/benchmarks.md)."""
    return d_pos


Form = Callable[[torch.Tensor, torch.Tensor, float], torch.Tensor]
# distill.triplet_form (config.TripletForm) -> how d(a, p) and d(a, n) make the loss
FORMS: dict[str, Form] = {"hinge": hinge, "pull": pull}


def relabelled_triplet(own: Gaussian, relabelled: Gaussian, anchors: torch.Tensor,
                       ranks: torch.Tensor, mine: torch.Tensor, margin: float,
                       distance: Distance = kl_divergence, form: Form = hinge) -> torch.Tensor:
    """Eq. 13 per local task i: mean over j != i of
    [d(q(x_{j->i}), q(c_{i,j})) - d(q(x_{j->i}), q(x_j)) + m]_+, d = KL(. || .) by default
    (`form` = pull: the first term alone).

    own: per-transition factors of every task's context c_j, (K, Nc, L).
    relabelled: factors of c_j relabelled as task i, (K_l, K, Nc, L).
    anchors: which relabelled transitions form x_{j->i}, (K_l, K, Nc) bool.
    ranks: a random rank of each of c_i's transitions per pair; the |x_j| lowest form c_{i,j}.
    mine: the global index of each local task, (K_l,).
    Sets are zero-padded and masked in the product of Gaussians; a pair with no anchor adds
    nothing and is left out of the mean (the official code added m for it). Returns (K_l,).
    """
    k_l, k, nc = anchors.shape
    count = anchors.sum(-1)
    anchor = product_of_gaussians(relabelled.mean, relabelled.var, anchors)
    expand = lambda t: t.unsqueeze(0).expand(k_l, k, nc, t.shape[-1])  # noqa: E731
    negative = product_of_gaussians(expand(own.mean), expand(own.var), anchors)
    positive_mask = ranks < count.unsqueeze(-1)
    mine_mean = own.mean[mine].unsqueeze(1).expand(k_l, k, nc, own.mean.shape[-1])
    mine_var = own.var[mine].unsqueeze(1).expand(k_l, k, nc, own.var.shape[-1])
    positive = product_of_gaussians(mine_mean, mine_var, positive_mask)
    valid = count > 0
    per_pair = form(distance(anchor, positive), distance(anchor, negative), margin)
    per_pair = torch.where(valid, per_pair, torch.zeros_like(per_pair))
    return per_pair.sum(-1) / valid.sum(-1).clamp_min(1)


def mine_hardest(divergence: torch.Tensor, mine: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Indices (task, set) of the hardest positive and negative of each anchor.

    divergence: d(anchor, candidate), (K_l, N, K, N). The positive is the candidate of the
    anchor's own task (not itself) with the largest divergence, the negative the candidate of
    another task with the smallest. Returns two (K_l, N) flat indices into the (K, N) grid.
    """
    k_l, n, k, _ = divergence.shape
    device = divergence.device
    task = torch.arange(k, device=device).view(1, 1, k, 1)
    same = task == mine.view(k_l, 1, 1, 1)
    sets = torch.arange(n, device=device)
    itself = same & (sets.view(1, 1, 1, n) == sets.view(1, n, 1, 1))
    flat = lambda t: t.reshape(k_l, n, k * n)  # noqa: E731
    inf = torch.tensor(float("inf"), device=device)
    pos = flat(torch.where(same & ~itself, divergence, -inf)).argmax(-1)
    neg = flat(torch.where(~same, divergence, inf)).argmin(-1)
    return pos, neg


def hardest_pair_triplet(posteriors: Gaussian, mine: torch.Tensor, margin: float,
                         distance: Distance = kl_divergence, form: Form = hinge) -> torch.Tensor:
    """[d(a, p) - d(a, n) + m]_+ for every anchor posterior of the local tasks, (K_l, N),
    d = KL(. || .) by default (`form` = pull: d(a, p) of the hardest positive alone).

    posteriors: every task's N candidate-context posteriors, (K, N, L); the official code sums
    these over anchors."""
    k, n, dim = posteriors.mean.shape
    anchor = Gaussian(posteriors.mean[mine][:, :, None, None], posteriors.var[mine][:, :, None, None])
    divergence = distance(anchor, Gaussian(posteriors.mean[None, None], posteriors.var[None, None]))
    with torch.no_grad():
        pos, neg = mine_hardest(divergence, mine)
    flat = divergence.reshape(len(mine), n, k * n)
    d_pos = flat.gather(-1, pos.unsqueeze(-1)).squeeze(-1)
    d_neg = flat.gather(-1, neg.unsqueeze(-1)).squeeze(-1)
    return form(d_pos, d_neg, margin)
