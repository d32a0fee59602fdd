"""The task inference module q_phi (PEARL's, Table 4) and closed-form Gaussian KL."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import nn
from torch.nn import functional as F

from mtbrl.nets.mlp import MLP
from mtbrl.nets.standardise import identity_where_missing, standardiser


class Gaussian(NamedTuple):
    """A diagonal Gaussian; `mean` and `var` have shape (..., latent_dim)."""

    mean: torch.Tensor
    var: torch.Tensor

    def sample(self, generator: torch.Generator | None = None) -> torch.Tensor:
        """A draw; with a generator, the noise comes from the generator's device (the same
        numbers wherever the Gaussian lives)."""
        noise = torch.randn(self.mean.shape, generator=generator, dtype=self.mean.dtype,
                            device=self.mean.device if generator is None else generator.device)
        return self.mean + self.var.sqrt() * noise.to(self.mean.device)

    def rsample(self, noise: torch.Tensor) -> torch.Tensor:
        """Reparameterised sample from a given standard-normal `noise`."""
        return self.mean + self.var.sqrt() * noise


def standard_normal(shape: Sequence[int], like: torch.Tensor) -> Gaussian:
    return Gaussian(torch.zeros(*shape, dtype=like.dtype, device=like.device),
                    torch.ones(*shape, dtype=like.dtype, device=like.device))


def kl_divergence(p: Gaussian, q: Gaussian) -> torch.Tensor:
    """KL(p || q) between diagonal Gaussians in closed form, summed over the last dim."""
    ratio = p.var / q.var
    return 0.5 * (ratio + (q.mean - p.mean).square() / q.var - 1.0 - ratio.log()).sum(-1)


def kl_standard_normal(p: Gaussian) -> torch.Tensor:
    """KL(p || N(0, I)), the regulariser of Eq. 14."""
    return 0.5 * (p.var + p.mean.square() - 1.0 - p.var.log()).sum(-1)


def product_of_gaussians(mean: torch.Tensor, var: torch.Tensor,
                         mask: torch.Tensor | None = None) -> Gaussian:
    """Combine per-transition factors (..., N, d) into one posterior (..., d) (PEARL).

    precision = sum_n mask_n / var_n, mean = var_post * sum_n mask_n * mean_n / var_n.
    Padded entries (mask 0) have no effect; a set with no valid entry gives the prior N(0, I).
    """
    precision = var.reciprocal()
    if mask is not None:
        precision = precision * mask.unsqueeze(-1).to(precision.dtype)
    total = precision.sum(-2)
    empty = total <= 0
    total = torch.where(empty, torch.ones_like(total), total)  # keeps gradients finite
    post_var = total.reciprocal()
    post_mean = post_var * (precision * mean).sum(-2)
    return Gaussian(torch.where(empty, torch.zeros_like(post_mean), post_mean),
                    torch.where(empty, torch.ones_like(post_var), post_var))


class ContextEncoder(nn.Module):
    """q_phi(z | c): per-transition MLP (s, a, r, s') -> (mu, softplus sigma^2), then a product.
    With `standardise` the transitions are standardised first (`self.inputs`, fitted by the
    method that owns the encoder); without it `self.inputs` is the identity."""

    def __init__(self, transition_dim: int, latent_dim: int, hidden: Sequence[int] = (200, 200, 200),
                 init: str = "torch", device: torch.device | str | None = None,
                 standardise: bool = False):
        super().__init__()
        self.latent_dim = latent_dim
        self.transition_dim = transition_dim
        self.inputs = standardiser(transition_dim, standardise, device)
        self.net = MLP(transition_dim, hidden, 2 * latent_dim, init, device=device)

    def __setstate__(self, state: dict) -> None:
        super().__setstate__(state)
        identity_where_missing(self, "inputs")

    def factors(self, context: torch.Tensor) -> Gaussian:
        mean, raw = self.net(self.inputs(context)).chunk(2, dim=-1)
        return Gaussian(mean, F.softplus(raw).clamp_min(1e-7))

    def forward(self, context: torch.Tensor, mask: torch.Tensor | None = None) -> Gaussian:
        """context (..., N, transition_dim), mask (..., N) -> posterior with batch shape (...)."""
        factors = self.factors(context)
        return product_of_gaussians(factors.mean, factors.var, mask)

    def prior(self, *batch_shape: int, like: torch.Tensor | None = None) -> Gaussian:
        ref = like if like is not None else next(self.parameters())
        return standard_normal((*batch_shape, self.latent_dim), ref)
