"""Batch-Constrained deep Q-learning (Fujimoto et al. 2019), the Stage 1 teacher of each task.

As the reference implementation (sfujim/BCQ) with the paper's lr 3e-4 (appendix C.1):
a perturbation actor xi, twin critics with the soft-clipped double-Q target over sampled
candidates, and a conditional VAE G whose latent is clipped when sampling (SPEC.md, Stage 1).
"""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from mtbrl.config import BCQConfig
from mtbrl.data import Transitions
from mtbrl.nets import MLP, ConditionalVAE, EnsembleMLP, soft_update


class Perturbation(nn.Module):
    """xi(s, a): the action a moved by at most phi * max_action, clamped to the action box."""

    def __init__(self, in_dim: int, act_dim: int, hidden: tuple[int, ...], max_action: float,
                 phi: float):
        super().__init__()
        self.net = MLP(in_dim + act_dim, hidden, act_dim)
        self.max_action, self.phi = max_action, phi

    def unscaled(self, cond: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """max_action * tanh(net): what xi_D imitates (applied as a + phi * output)."""
        return self.max_action * torch.tanh(self.net(cond, action))

    def forward(self, cond: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return (action + self.phi * self.unscaled(cond, action)).clamp(-self.max_action,
                                                                        self.max_action)


def soft_clipped_double_q(q: torch.Tensor, lmbda: float) -> torch.Tensor:
    """lambda * min(Q1, Q2) + (1 - lambda) * max(Q1, Q2) over the leading critic dim (Eq. 20)."""
    return lmbda * q.amin(0) + (1 - lmbda) * q.amax(0)


def select_action(q1, decoder_sample, perturb, cond: torch.Tensor, n: int) -> torch.Tensor:
    """Eq. 17 / appendix B: n candidates per state, perturbed, the argmax of Q1. cond (B, d)."""
    rep = cond.repeat_interleave(n, dim=0)
    cand = perturb(rep, decoder_sample(rep))
    q = q1(rep, cand).reshape(-1, n)
    best = q.argmax(dim=1)
    return cand.reshape(-1, n, cand.shape[-1])[torch.arange(len(best)), best]


class BCQ:
    """One task's BCQ: `update(batch) -> metrics`, `act(obs)`, `state_dict`, `load_state_dict`."""

    def __init__(self, obs_dim: int, act_dim: int, max_action: float, cfg: BCQConfig,
                 cond_dim: int | None = None, device: str | torch.device = "cpu"):
        """`cond_dim` is what the networks read besides the action (default: the state)."""
        self.cfg = cfg
        self.device = torch.device(device)
        cond_dim = obs_dim if cond_dim is None else cond_dim
        self.actor = Perturbation(cond_dim, act_dim, cfg.actor_hidden, max_action, cfg.phi).to(self.device)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic = EnsembleMLP(2, cond_dim + act_dim, cfg.critic_hidden, 1).to(self.device)
        self.critic_target = copy.deepcopy(self.critic)
        self.vae = ConditionalVAE(cond_dim, act_dim, 2 * act_dim, cfg.vae_hidden, max_action).to(self.device)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr)
        self.vae_opt = torch.optim.Adam(self.vae.parameters(), lr=cfg.lr)
        self.steps = 0

    def q1(self, cond: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.critic(cond, action)[0]

    def td_target(self, reward, next_cond, terminal) -> torch.Tensor:
        """y = r + gamma (1 - terminal) max over n candidates of the soft-clipped double Q."""
        with torch.no_grad():
            n = self.cfg.n_candidates
            rep = next_cond.repeat_interleave(n, dim=0)
            cand = self.actor_target(rep, self.vae.sample(rep))
            q = soft_clipped_double_q(self.critic_target(rep, cand), self.cfg.lmbda)
            best = q.reshape(-1, n).max(dim=1, keepdim=True).values
            return reward + self.cfg.gamma * (1 - terminal) * best

    def critic_loss(self, cond, action, reward, next_cond, terminal) -> torch.Tensor:
        """Sum over both critics of the mean squared error to the target y."""
        target = self.td_target(reward, next_cond, terminal)
        return (self.critic(cond, action) - target).square().mean(dim=(1, 2)).sum()

    def actor_loss(self, cond: torch.Tensor) -> torch.Tensor:
        """-Q1(s, xi(s, a)) for VAE-sampled a: the perturbation seeks value near the data."""
        with torch.no_grad():
            sampled = self.vae.sample(cond)
        return -self.q1(cond, self.actor(cond, sampled)).mean()

    @staticmethod
    def _step(opt: torch.optim.Optimizer, loss: torch.Tensor) -> None:
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def update_targets(self) -> None:
        soft_update(self.critic_target, self.critic, self.cfg.tau)
        soft_update(self.actor_target, self.actor, self.cfg.tau)
        self.steps += 1

    def update(self, batch: Transitions) -> dict[str, float]:
        """VAE, then critics, then perturbation, then targets: the reference's order."""
        vae_loss = self.vae.loss(batch.obs, batch.action)
        self._step(self.vae_opt, vae_loss)
        critic_loss = self.critic_loss(batch.obs, batch.action, batch.reward, batch.next_obs,
                                       batch.terminal)
        self._step(self.critic_opt, critic_loss)
        actor_loss = self.actor_loss(batch.obs)
        self._step(self.actor_opt, actor_loss)
        self.update_targets()
        return {"vae_loss": vae_loss.item(), "critic_loss": critic_loss.item(),
                "actor_loss": actor_loss.item()}

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        cond = torch.as_tensor(obs, dtype=torch.float32, device=self.device).reshape(1, -1)
        return select_action(self.q1, self.vae.sample, self.actor, cond,
                             self.cfg.n_candidates)[0].cpu().numpy()

    def q1_network(self) -> MLP:
        """Q1 as a standalone MLP (what Q_D distils)."""
        return self.critic.member(0)

    def state_dict(self) -> dict:
        names = ("actor", "actor_target", "critic", "critic_target", "vae", "actor_opt",
                 "critic_opt", "vae_opt")
        return {**{n: getattr(self, n).state_dict() for n in names}, "steps": self.steps}

    def load_state_dict(self, state: dict) -> None:
        for name in ("actor", "actor_target", "critic", "critic_target", "vae", "actor_opt",
                     "critic_opt", "vae_opt"):
            getattr(self, name).load_state_dict(state[name])
        self.steps = int(state["steps"])
