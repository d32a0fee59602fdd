"""Soft actor-critic with twin critics, target critics and automatic entropy tuning.

Used twice: Stage 0 collects each task batch with it, and transfer (Alg. 9) starts it from the
multi-task policy with
`separate_critic_batches` (each critic its own mini-batch) and a `policy_target_rate`.

`members` independent agents (one per task) can live in one object: every network is a batched
ensemble (nets/ensemble.py) and every tensor has a leading member dim, so M tasks cost one
batched matmul per layer instead of M small ones. Losses are summed over members, so each
member's gradients, and Adam's per-element steps, are exactly those of a lone agent.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from mtbrl.config import SACConfig
from mtbrl.data import Transitions
from mtbrl.nets import EnsembleMLP, adam, soft_update

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


def _lead(t: torch.Tensor) -> torch.Tensor:
    """(B, d) -> (1, B, d): the member dim of a lone agent."""
    return t.unsqueeze(0) if t.dim() == 2 else t


class TanhGaussianPolicy(nn.Module):
    """pi(a|s): a = max_action * tanh(u), u ~ N(mu(s), sigma(s)); log-prob with the tanh correction."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], max_action: float,
                 members: int = 1, device: torch.device | str | None = None):
        super().__init__()
        self.net = EnsembleMLP(members, obs_dim, hidden, 2 * act_dim, device=device)
        self.max_action = max_action

    def gaussian(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and std of the pre-tanh Gaussian, (M, B, act_dim)."""
        mean, log_std = self.net(obs).chunk(2, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp()

    def forward(self, obs: torch.Tensor, deterministic: bool = False):
        """(action, log_prob): a reparameterised sample and its log-density (summed over dims)."""
        action, log_prob, _, _ = self.sample(obs, deterministic)
        return action, log_prob

    def sample(self, obs: torch.Tensor, deterministic: bool = False):
        """(action, log_prob, mean, log_std): `forward`'s sample and log-density, and the pre-tanh
        Gaussian it came from (what PEARL's policy regularisers read)."""
        mean, std = self.gaussian(obs)
        u = mean if deterministic else mean + std * torch.randn_like(mean)
        log_std = std.log()
        log_prob = -0.5 * ((u - mean) / std).square() - log_std - 0.5 * math.log(2 * math.pi)
        # log |da/du| = log max_action + log(1 - tanh(u)^2), computed stably
        log_det = math.log(self.max_action) + 2 * (math.log(2) - u - F.softplus(-2 * u))
        return (self.max_action * torch.tanh(u), (log_prob - log_det).sum(-1, keepdim=True),
                mean, log_std)

    def gaussian_log_likelihood(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """log N(action / max_action; mu_s, Sigma_s) under the pre-tanh Gaussian, summed over
        dims: Alg. 8 line 5, J = -1/2 log|Sigma_s| - 1/2 (a - mu_s)^T Sigma_s^-1 (a - mu_s) + c,
        as the official train_to_imitate computes it (no atanh of the action, which would send
        the actions at +-max_action to outliers; max_action is 1 for every env here, so this is
        the stored action itself)."""
        mean, std = self.gaussian(obs)
        a = _lead(action) / self.max_action
        log_prob = -0.5 * ((a - mean) / std).square() - std.log() - 0.5 * math.log(2 * math.pi)
        return log_prob.sum(-1, keepdim=True)


class SAC:
    """SAC agent(s): `act`, `update(batch) -> metrics`, `state_dict`, `load_state_dict`.

    Critics read (s, a, extra) where `critic_extra` is an optional fixed vector appended to
    every critic input (the task identity z of Alg. 9, so Q_D can initialise both critics).
    """

    def __init__(self, obs_dim: int, act_dim: int, max_action: float, cfg: SACConfig,
                 critic_extra: torch.Tensor | None = None, members: int = 1,
                 device: str | torch.device = "cpu"):
        self.cfg, self.members, self.act_dim = cfg, members, act_dim
        self.device = torch.device(device)
        extra_dim = 0 if critic_extra is None else critic_extra.numel()
        self.critic_extra = None if critic_extra is None else critic_extra.reshape(1, 1, -1).to(self.device)
        self.policy = TanhGaussianPolicy(obs_dim, act_dim, cfg.policy_hidden, max_action,
                                         members, self.device)
        # critics 2m and 2m+1 are member m's twins: one batched module for all of them
        self.critic = EnsembleMLP(2 * members, obs_dim + act_dim + extra_dim, cfg.q_hidden, 1,
                                  device=self.device)
        if cfg.separate_critic_batches:  # Alg. 9 line 1: both critics start identical
            self.critic.layers.load_state_dict(_twin_copies(self.critic).layers.state_dict())
        self.critic_target = copy.deepcopy(self.critic)
        self.policy_target = copy.deepcopy(self.policy) if cfg.policy_target_rate else None
        self.log_alpha = torch.full((members, 1, 1), math.log(cfg.init_alpha), device=self.device,
                                    requires_grad=True)
        self.target_entropy = -float(act_dim)
        self.policy_opt = adam(self.policy.parameters(), cfg.lr)
        self.critic_opt = adam(self.critic.parameters(), cfg.lr)
        self.alpha_opt = adam([self.log_alpha], cfg.lr)
        self.steps = 0

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.exp().detach()

    def _q(self, net: nn.Module, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Both critics of every member on (M, B, .) inputs (shared by the twins) -> (M, 2, B, 1),
        or on (M, 2, B, .) inputs (one batch per twin, Alg. 9)."""
        parts = [obs, action]
        if self.critic_extra is not None:
            parts.append(self.critic_extra.expand(*obs.shape[:-1], -1))
        x = torch.cat(parts, dim=-1)
        x = x.repeat_interleave(2, dim=0) if x.dim() == 3 else x.flatten(0, 1)
        return net(x).view(self.members, 2, *x.shape[1:-1], 1)

    def load_critics(self, q: nn.Module) -> None:
        """Initialise every critic (and target) from one (s, a, extra) -> 1 MLP, e.g. Q_D (Alg. 9)."""
        self.critic.load_state_dict(EnsembleMLP.stack([q] * 2 * self.members).state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """obs (M, d) -> actions (M, act_dim); a lone agent also takes (d,) -> (act_dim,)."""
        obs = np.asarray(obs)
        obs_t = torch.as_tensor(obs, dtype=torch.float32, device=self.device).reshape(self.members, 1, -1)
        action, _ = self.policy(obs_t, deterministic)
        return action.reshape(*obs.shape[:-1], self.act_dim).cpu().numpy()

    def td_target(self, batch: Transitions) -> torch.Tensor:
        """y = scale * r + gamma (1 - d) (min_j Q'_j(s', a') - alpha log pi(a'|s')), a' ~ pi(s')."""
        with torch.no_grad():
            next_action, next_logp = self.policy(batch.next_obs)
            q_next = self._q(self.critic_target, batch.next_obs, next_action).min(1).values
            soft = q_next - self.alpha * next_logp
            return self.cfg.reward_scale * batch.reward + self.cfg.gamma * (1 - batch.terminal) * soft

    def critic_loss(self, batch: Transitions, batch2: Transitions | None = None) -> torch.Tensor:
        """Both critics' mean squared TD errors, summed over critics and members; with `batch2`
        the second critic of each member learns on it (Alg. 9 lines 10-14)."""
        batch = Transitions(*map(_lead, batch))
        if batch2 is None:
            q = self._q(self.critic, batch.obs, batch.action)
            target = self.td_target(batch).unsqueeze(1)
        else:
            batch2 = Transitions(*map(_lead, batch2))
            q = self._q(self.critic, torch.stack([batch.obs, batch2.obs], 1),
                        torch.stack([batch.action, batch2.action], 1))
            target = torch.stack([self.td_target(batch), self.td_target(batch2)], 1)
        return (q - target).square().mean(dim=(2, 3)).sum()

    def policy_loss(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """E[alpha log pi(a|s) - min_j Q_j(s, a)] summed over members, and the log-probs."""
        obs = _lead(obs)
        action, logp = self.policy(obs)
        q = self._q(self.critic, obs, action).min(1).values
        return (self.alpha * logp - q).mean(dim=(1, 2)).sum(), logp

    def step_critics(self, loss: torch.Tensor) -> None:
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()

    def step_policy(self, obs: torch.Tensor) -> dict[str, float]:
        """One policy and temperature step, then the target updates (critics, optional policy)."""
        loss, logp = self.policy_loss(obs)
        self.policy_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.policy_opt.step()
        alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean(dim=(1, 2)).sum()
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()
        soft_update(self.critic_target, self.critic, self.cfg.tau)
        if self.policy_target is not None:  # the acting policy becomes its smoothed target
            soft_update(self.policy_target, self.policy, self.cfg.policy_target_rate)
            self.policy.load_state_dict(self.policy_target.state_dict())
        self.steps += 1
        return {"policy_loss": loss.item() / self.members, "alpha": self.alpha.mean().item(),
                "entropy": -logp.mean().item()}

    def update(self, batch: Transitions, batch2: Transitions | None = None) -> dict[str, float]:
        """One gradient step on every network. Alg. 9 passes a second batch for critic 2.
        Batches may live anywhere; they are moved to the agent's device here."""
        batch = batch.to(self.device)
        batch2 = None if batch2 is None else batch2.to(self.device)
        loss = self.critic_loss(batch, batch2)
        self.step_critics(loss)
        metrics = self.step_policy((batch if batch2 is None else batch2).obs)
        return {"critic_loss": loss.item() / self.members, **metrics}

    def state_dict(self) -> dict:
        modules = {"policy": self.policy, "critic": self.critic, "critic_target": self.critic_target,
                   "policy_opt": self.policy_opt, "critic_opt": self.critic_opt,
                   "alpha_opt": self.alpha_opt}
        if self.policy_target is not None:
            modules["policy_target"] = self.policy_target
        state = {name: m.state_dict() for name, m in modules.items()}
        return {**state, "log_alpha": self.log_alpha.detach().clone(), "steps": self.steps}

    def load_state_dict(self, state: dict) -> None:
        for name in ("policy", "critic", "critic_target", "policy_opt", "critic_opt", "alpha_opt"):
            getattr(self, name).load_state_dict(state[name])
        if self.policy_target is not None:
            self.policy_target.load_state_dict(state["policy_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.steps = int(state["steps"])


def _twin_copies(critic: EnsembleMLP) -> EnsembleMLP:
    """Each member's second critic replaced by a copy of its first."""
    members = [critic.member(2 * (i // 2)) for i in range(critic.members)]
    return EnsembleMLP.stack(members)
