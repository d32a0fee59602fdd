"""The conditional VAE of BCQ (the candidate action generator G), for M members at once."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from mtbrl.nets.device import autocast, resolve_precision
from mtbrl.nets.ensemble import EnsembleMLP


class ConditionalVAE(nn.Module):
    """Encoder (cond, a) -> (mean, log_std in [-4, 15]); decoder (cond, nu) -> max_action * tanh.

    `cond` is the state for BCQ and (state, z) for Contextual BCQ (Eq. 19). Sampling draws
    nu ~ N(0, 1) clipped to [-latent_clip, latent_clip] (0.5 in the reference BCQ). Inputs are
    (M, B, .) for M members (or (B, .), shared by all members).

    `precision` "bf16" runs both networks under bf16 autocast (their outputs back in fp32): at
    Contextual BCQ's quickstart size the 512-wide decoder, fed n_candidates samples per target
    transition, is most of a training step. "fp32" (the default, the official code's) runs them
    as they are; "auto" is resolved here, on the VAE's device (nets/device.py, resolve_precision).
    """

    precision = "fp32"  # a class default: a VAE pickled before the option acts as it did

    def __init__(self, cond_dim: int, action_dim: int, latent_dim: int, hidden: Sequence[int],
                 max_action: float, latent_clip: float = 0.5, members: int = 1,
                 device: torch.device | str | None = None, precision: str = "fp32"):
        super().__init__()
        self.latent_dim, self.max_action, self.latent_clip = latent_dim, max_action, latent_clip
        self.precision = resolve_precision(precision, torch.device(device or "cpu"))
        self.encoder = EnsembleMLP(members, cond_dim + action_dim, hidden, 2 * latent_dim, device=device)
        self.decoder = EnsembleMLP(members, cond_dim + latent_dim, hidden, action_dim, device=device)

    def _run(self, net: EnsembleMLP, *inputs: torch.Tensor) -> torch.Tensor:
        with autocast(inputs[0].device, self.precision):
            out = net(*inputs)
        return out.float()

    def encode(self, cond: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self._run(self.encoder, cond, action).chunk(2, dim=-1)
        return mean, log_std.clamp(-4.0, 15.0).exp()

    def decode(self, cond: torch.Tensor, nu: torch.Tensor) -> torch.Tensor:
        return self.max_action * torch.tanh(self._run(self.decoder, cond, nu))

    def sample(self, cond: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        nu = torch.randn(*cond.shape[:-1], self.latent_dim, generator=generator, dtype=cond.dtype,
                         device=cond.device if generator is None else generator.device)
        nu = nu.to(cond.device)
        return self.decode(cond, nu.clamp(-self.latent_clip, self.latent_clip))

    def loss(self, cond: torch.Tensor, action: torch.Tensor, kl_weight: float = 0.5) -> torch.Tensor:
        """Reconstruction MSE + kl_weight * KL(N(mean, std) || N(0, I)) (reference BCQ, Eq. 19),
        averaged within each member and summed over members."""
        mean, std = self.encode(cond, action)
        recon = self.decode(cond, mean + std * torch.randn_like(std))
        kl = -0.5 * (1 + std.square().log() - mean.square() - std.square())
        return ((recon - action).square().mean(dim=(-2, -1)) + kl_weight * kl.mean(dim=(-2, -1))).sum()
