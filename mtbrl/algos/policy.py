"""The multi-task policy: q_phi, Q_D, G_D, xi_D and the action selection of Eq. 17.

Every policy evaluated by Alg. 5 offers `infer(context) -> Gaussian` and `act(obs, z)`;
`Students` is the distilled one, and the baselines implement the same two methods. What the
three policies with a task encoder share (the prior for an empty context, inputs moved to the
policy's device) is `EncoderPolicy`; Eq. 17 itself is `bcq.select_action`, used by all of them.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch
from torch import nn

from mtbrl.algos.bcq import select_action
from mtbrl.config import DistillConfig
from mtbrl.nets import (MLP, ContextEncoder, Gaussian, fold_into_first_layer, identity_where_missing,
                        module_device, standardiser)


class ContextPolicy(Protocol):
    """Alg. 5's view of a policy (every implementation is an nn.Module: `to` moves its weights)."""

    def infer(self, context: torch.Tensor) -> Gaussian: ...

    def act(self, obs: np.ndarray, z: torch.Tensor) -> np.ndarray: ...

    def to(self, device: torch.device | str) -> "ContextPolicy": ...


class EncoderPolicy(nn.Module):
    """A ContextPolicy whose z comes from a task encoder `self.encoder` (q_phi or q_psi):
    the prior N(0, I) for an empty context, else the posterior of the context's transitions.
    Inputs may come from anywhere (numpy, CPU tensors); they are moved to the policy's device."""

    encoder: ContextEncoder

    @property
    def device(self) -> torch.device:
        return module_device(self)

    @torch.no_grad()
    def infer(self, context: torch.Tensor) -> Gaussian:
        if context.shape[0] == 0:
            return self.encoder.prior()
        return self.encoder(context.to(self.device, torch.float32))

    def inputs(self, obs: np.ndarray, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """obs as a (1, d) float32 tensor and z as (1, L), both on the policy's device."""
        obs_t = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=self.device)
        return obs_t.reshape(1, -1), z.to(self.device).reshape(1, -1)


class Students(EncoderPolicy):
    """q_phi (s, a, r, s') -> z; Q_D (s, a, z); G_D (s, nu, z) and xi_D (s, a_hat, z) with
    max_action * tanh heads, xi_D applied as a_hat + phi * xi_D (SPEC.md, Stage 2).

    With `cfg.standardise` every network reads s (and q_phi its whole transition but a)
    standardised by the training data's statistics (fitted by the method, `Stage2Base.
    fit_standardisers`); not in the official code, whose networks read raw observations: at the
    quickstart's sizes it halves G_D's error against the teachers' decoders (docs/benchmarks.md)."""

    def __init__(self, obs_dim: int, act_dim: int, max_action: float, cfg: DistillConfig,
                 phi: float = 0.05, n_candidates: int | None = None,
                 device: torch.device | str = "cpu"):
        super().__init__()
        latent, nu_dim = cfg.latent_dim, 2 * act_dim
        self.max_action, self.phi, self.nu_dim = max_action, phi, nu_dim
        self.n_candidates = n_candidates or cfg.n_candidates
        self.encoder = ContextEncoder(2 * obs_dim + act_dim + 1, latent, cfg.encoder_hidden, cfg.init,
                                      device=device, standardise=cfg.standardise)
        self.obs_inputs = standardiser(obs_dim, cfg.standardise, device)
        self.q = MLP(obs_dim + act_dim + latent, cfg.q_hidden, 1, cfg.init, device=device)
        self.g = MLP(obs_dim + nu_dim + latent, cfg.g_hidden, act_dim, cfg.init, device=device)
        self.xi = MLP(obs_dim + act_dim + latent, cfg.xi_hidden, act_dim, cfg.init, device=device)
        self.policy_z = cfg.policy_z

    def __setstate__(self, state: dict) -> None:
        super().__setstate__(state)
        identity_where_missing(self, "obs_inputs")
        self.__dict__.setdefault("policy_z", "sample")  # pickled before the setting

    @torch.no_grad()
    def infer(self, context: torch.Tensor) -> Gaussian:
        """The prior or posterior (EncoderPolicy.infer); with `policy_z: mean` collapsed onto its
        mean (variance 0), so every draw of Alg. 5 is the mean: z = 0 before any context."""
        posterior = super().infer(context)
        if self.policy_z == "mean":
            return Gaussian(posterior.mean, torch.zeros_like(posterior.var))
        return posterior

    def raw_value_net(self) -> MLP:
        """A copy of Q_D's MLP that reads raw (s, a, z): the standardisation folded in."""
        return fold_into_first_layer(self.q, self.obs_inputs)

    def value(self, obs, action, z) -> torch.Tensor:
        return self.q(self.obs_inputs(obs), action, z)

    def generate(self, obs, nu, z) -> torch.Tensor:
        return self.max_action * torch.tanh(self.g(self.obs_inputs(obs), nu, z))

    def perturbation(self, obs, action, z) -> torch.Tensor:
        return self.max_action * torch.tanh(self.xi(self.obs_inputs(obs), action, z))

    @torch.no_grad()
    def select(self, obs: torch.Tensor, z: torch.Tensor, generator=None) -> torch.Tensor:
        """Eq. 17: n candidates a_m = G_D(s, nu_m, z) with nu_m ~ N(0, I) clipped to 0.5,
        corrected by xi_D, argmax Q_D (`bcq.select_action` with cond = (s, z)). obs (B, d)."""
        d = obs.shape[-1]
        cond = torch.cat([obs, z.expand(obs.shape[0], -1)], -1)

        def sample(c):
            nu = torch.randn(c.shape[0], self.nu_dim, generator=generator,
                             device=c.device if generator is None else generator.device)
            return self.generate(c[:, :d], nu.to(c.device).clamp(-0.5, 0.5), c[:, d:])

        def perturb(c, a):
            return (a + self.phi * self.perturbation(c[:, :d], a, c[:, d:])).clamp(
                -self.max_action, self.max_action)

        def q1(c, a):
            return self.value(c[:, :d], a, c[:, d:])

        return select_action(q1, sample, perturb, cond, self.n_candidates)

    def act(self, obs: np.ndarray, z: torch.Tensor) -> np.ndarray:
        obs_t, z_t = self.inputs(obs, z)
        return self.select(obs_t, z_t)[0].cpu().numpy()
