"""The multi-task policy: q_phi, Q_D, G_D, xi_D and the action selection of Eq. 17.

Every policy evaluated by Alg. 5 offers `infer(context) -> Gaussian` and `act(obs, z)`;
`Students` is the distilled one, and the baselines implement the same two methods.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch
from torch import nn

from mtbrl.config import DistillConfig
from mtbrl.nets import MLP, ContextEncoder, Gaussian


class ContextPolicy(Protocol):
    def infer(self, context: torch.Tensor) -> Gaussian: ...

    def act(self, obs: np.ndarray, z: torch.Tensor) -> np.ndarray: ...


class Students(nn.Module):
    """q_phi (s, a, r, s') -> z; Q_D (s, a, z); G_D (s, nu, z) and xi_D (s, a_hat, z) with
    max_action * tanh heads, xi_D applied as a_hat + phi * xi_D (SPEC.md, Stage 2)."""

    def __init__(self, obs_dim: int, act_dim: int, max_action: float, cfg: DistillConfig,
                 phi: float = 0.05, n_candidates: int | None = None):
        super().__init__()
        latent, nu_dim = cfg.latent_dim, 2 * act_dim
        self.max_action, self.phi, self.nu_dim = max_action, phi, nu_dim
        self.n_candidates = n_candidates or cfg.n_candidates
        self.encoder = ContextEncoder(2 * obs_dim + act_dim + 1, latent, cfg.encoder_hidden, cfg.init)
        self.q = MLP(obs_dim + act_dim + latent, cfg.q_hidden, 1, cfg.init)
        self.g = MLP(obs_dim + nu_dim + latent, cfg.g_hidden, act_dim, cfg.init)
        self.xi = MLP(obs_dim + act_dim + latent, cfg.xi_hidden, act_dim, cfg.init)

    def generate(self, obs, nu, z) -> torch.Tensor:
        return self.max_action * torch.tanh(self.g(obs, nu, z))

    def perturbation(self, obs, action, z) -> torch.Tensor:
        return self.max_action * torch.tanh(self.xi(obs, action, z))

    @torch.no_grad()
    def select(self, obs: torch.Tensor, z: torch.Tensor, generator=None) -> torch.Tensor:
        """Eq. 17: n candidates a_m = G_D(s, nu_m, z), corrected by xi_D, argmax Q_D. obs (B, d)."""
        n = self.n_candidates
        rep = obs.repeat_interleave(n, dim=0)
        zr = z.expand(obs.shape[0], -1).repeat_interleave(n, dim=0)
        nu = torch.randn(rep.shape[0], self.nu_dim, generator=generator).clamp(-0.5, 0.5)
        cand = self.generate(rep, nu, zr)
        cand = (cand + self.phi * self.perturbation(rep, cand, zr)).clamp(-self.max_action,
                                                                           self.max_action)
        best = self.q(rep, cand, zr).reshape(-1, n).argmax(dim=1)
        return cand.reshape(-1, n, cand.shape[-1])[torch.arange(obs.shape[0]), best]

    # -- the ContextPolicy protocol ------------------------------------------------------------
    @torch.no_grad()
    def infer(self, context: torch.Tensor) -> Gaussian:
        if context.shape[0] == 0:
            return self.encoder.prior()
        return self.encoder(context)

    def act(self, obs: np.ndarray, z: torch.Tensor) -> np.ndarray:
        obs_t = torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1)
        return self.select(obs_t, z.reshape(1, -1))[0].numpy()
