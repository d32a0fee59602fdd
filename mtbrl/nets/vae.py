"""The conditional VAE of BCQ (the candidate action generator G)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from mtbrl.nets.mlp import MLP


class ConditionalVAE(nn.Module):
    """Encoder (cond, a) -> (mean, log_std in [-4, 15]); decoder (cond, nu) -> max_action * tanh.

    `cond` is the state for BCQ and (state, z) for Contextual BCQ (Eq. 19). Sampling draws
    nu ~ N(0, 1) clipped to [-latent_clip, latent_clip] (0.5 in the reference BCQ).
    """

    def __init__(self, cond_dim: int, action_dim: int, latent_dim: int, hidden: Sequence[int],
                 max_action: float, latent_clip: float = 0.5):
        super().__init__()
        self.latent_dim = latent_dim
        self.max_action = max_action
        self.latent_clip = latent_clip
        self.encoder = MLP(cond_dim + action_dim, hidden, 2 * latent_dim)
        self.decoder = MLP(cond_dim + latent_dim, hidden, action_dim)

    def encode(self, cond: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.encoder(cond, action).chunk(2, dim=-1)
        return mean, log_std.clamp(-4.0, 15.0).exp()

    def decode(self, cond: torch.Tensor, nu: torch.Tensor) -> torch.Tensor:
        return self.max_action * torch.tanh(self.decoder(cond, nu))

    def sample_latent(self, batch_shape: Sequence[int], like: torch.Tensor,
                      generator: torch.Generator | None = None) -> torch.Tensor:
        nu = torch.randn(*batch_shape, self.latent_dim, generator=generator,
                         dtype=like.dtype, device=like.device)
        return nu.clamp(-self.latent_clip, self.latent_clip)

    def sample(self, cond: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return self.decode(cond, self.sample_latent(cond.shape[:-1], cond, generator))

    def loss(self, cond: torch.Tensor, action: torch.Tensor, kl_weight: float = 0.5,
             noise: torch.Tensor | None = None) -> torch.Tensor:
        """Reconstruction MSE + kl_weight * KL(N(mean, std) || N(0, I)) (reference BCQ, Eq. 19)."""
        mean, std = self.encode(cond, action)
        if noise is None:
            noise = torch.randn_like(std)
        recon = self.decode(cond, mean + std * noise)
        kl = -0.5 * (1 + (std.square()).log() - mean.square() - std.square()).mean()
        return (recon - action).square().mean() + kl_weight * kl
