"""Alg. 6: PEARL in the batch setting, with PEARL's own SAC (`PEARLSoftActorCritic`) on (s, z)
and the context encoder; context and RL batch are both sampled from each task's fixed batch. The
critic loss and the KL term train the encoder (line 11); the policy and V see z without
gradient, as in PEARL's code. It is evaluated by the shared Alg. 5 evaluator (the mean of
episodes report_from..end), where the official PEARL reported its last evaluation trajectory's
return. With `cfg.standardise`, s and the encoder's transitions are standardised as the full
model's (algos/policy.py, Students)."""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from mtbrl.algos.base import DataParallel, Stage2Base
from mtbrl.algos.policy import EncoderPolicy
from mtbrl.algos.sac import TanhGaussianPolicy
from mtbrl.config import PEARLConfig
from mtbrl.data import MultiTaskBatch
from mtbrl.nets import (ContextEncoder, EnsembleMLP, adam, identity_where_missing, kl_standard_normal,
                        soft_update, standardiser)


class PEARLSoftActorCritic:
    """The SAC of PEARL (Rakelly et al. 2019; its rlkit PEARLSoftActorCritic), which the
    official batch PEARL ran: Q1 and Q2, a state-value network V and a target V, no target Q.

    Q_j(x, a) -> reward_scale * r + gamma (1 - d) V'(x');  V(x) -> min_j Q_j(x, a~) - log pi(a~|x);
    policy: E[log pi(a~|x) - min_j Q_j(x, a~)] + mean_reg * mean(mu^2) + log_std_reg *
    mean(log sigma^2), with a~ ~ pi(.|x) reparameterised. The entropy weight is fixed at 1 (no
    temperature tuning): the reward scale sets the trade-off. x = (s, z) for every network.
    """

    def __init__(self, in_dim: int, act_dim: int, max_action: float, cfg: PEARLConfig,
                 lr: float, device: torch.device | str = "cpu"):
        self.cfg = cfg
        self.policy = TanhGaussianPolicy(in_dim, act_dim, cfg.hidden, max_action, device=device)
        self.q = EnsembleMLP(2, in_dim + act_dim, cfg.hidden, 1, device=device)  # Q1, Q2
        self.v = EnsembleMLP(1, in_dim, cfg.hidden, 1, device=device)
        self.v_target = copy.deepcopy(self.v)
        self.policy_opt = adam(self.policy.parameters(), lr)
        self.q_opt = adam(self.q.parameters(), lr)
        self.v_opt = adam(self.v.parameters(), lr)

    def q_target(self, reward: torch.Tensor, next_x: torch.Tensor,
                 terminal: torch.Tensor) -> torch.Tensor:
        """reward_scale * r + gamma (1 - d) V'(x'), (B, 1)."""
        with torch.no_grad():
            v_next = self.v_target(next_x)[0]
            return self.cfg.reward_scale * reward + self.cfg.gamma * (1 - terminal) * v_next

    def q_loss(self, x, action, reward, next_x, terminal) -> torch.Tensor:
        """Both critics' mean squared TD errors, summed over the two."""
        target = self.q_target(reward, next_x, terminal)
        return (self.q(x, action) - target).square().mean(dim=(1, 2)).sum()

    def min_q(self, x: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.q(x, action).min(0).values

    def policy_reg(self, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
        return (self.cfg.policy_mean_reg * mean.square().mean()
                + self.cfg.policy_log_std_reg * log_std.square().mean())

    def networks(self) -> list[nn.Module]:
        return [self.policy, self.q, self.v, self.v_target]

    def state_dict(self) -> dict:
        names = ("policy", "q", "v", "v_target", "policy_opt", "q_opt", "v_opt")
        return {name: getattr(self, name).state_dict() for name in names}

    def load_state_dict(self, state: dict) -> None:
        for name, part in state.items():
            getattr(self, name).load_state_dict(part)


class PEARLPolicy(EncoderPolicy):
    """The ContextPolicy of PEARL: the SAC policy's mean action on (s, z)."""

    def __init__(self, encoder: ContextEncoder, sac: PEARLSoftActorCritic, obs_inputs: nn.Module):
        super().__init__()
        self.encoder, self.policy, self.obs_inputs = encoder, sac.policy, obs_inputs

    def __setstate__(self, state: dict) -> None:
        super().__setstate__(state)
        identity_where_missing(self, "obs_inputs")

    @torch.no_grad()
    def act(self, obs: np.ndarray, z: torch.Tensor) -> np.ndarray:
        obs_t, z_t = self.inputs(obs, z)
        x = torch.cat([self.obs_inputs(obs_t), z_t], -1)
        return self.policy(x, deterministic=True)[0].reshape(-1).cpu().numpy()


class BatchPEARL(Stage2Base):
    """`train_step() -> metrics` over the local tasks; data-parallel like algos/distill.py."""

    def __init__(self, obs_dim: int, act_dim: int, max_action: float, cfg: PEARLConfig,
                 encoder_hidden: Sequence[int], batches: MultiTaskBatch, seed: int,
                 lr: float = 3e-4, parallel: DataParallel | None = None,
                 device: torch.device | str = "cpu"):
        super().__init__(batches, parallel, seed, device)
        torch.manual_seed(seed)
        self.encoder = ContextEncoder(2 * obs_dim + act_dim + 1, cfg.latent_dim, encoder_hidden,
                                      device=self.device, standardise=cfg.standardise)
        self.obs_inputs = standardiser(obs_dim, cfg.standardise, self.device)
        self.fit_standardisers(self.encoder, self.obs_inputs)
        self.sac = PEARLSoftActorCritic(obs_dim + cfg.latent_dim, act_dim, max_action, cfg, lr,
                                        device=self.device)
        self.encoder_opt = adam(self.encoder.parameters(), lr)
        self.cfg, self.n_tasks = cfg, self.parallel.n_tasks
        self.scale = self.parallel.mean_scale
        self.world_size = self.parallel.sum_scale

    @property
    def model(self) -> nn.Module:
        return nn.ModuleList([self.encoder, *self.sac.networks(), self.obs_inputs])

    def policy(self, device: torch.device | str = "cpu") -> PEARLPolicy:
        """A copy on `device` of what acts: the encoder and the SAC policy."""
        return copy.deepcopy(PEARLPolicy(self.encoder, self.sac, self.obs_inputs)).to(device).eval()

    def _stateful(self) -> dict:
        return {"sac": self.sac, "encoder": self.encoder, "encoder_opt": self.encoder_opt,
                "obs_inputs": self.obs_inputs}

    def train_step(self) -> dict[str, float]:
        """One step of PEARL's _take_step order: encoder and Q (Q's loss plus the KL), V, the
        target V, then the policy (on the updated Q)."""
        sac, k_l = self.sac, len(self.local)
        context = self.streams.sample(self.cfg.context_size).context()  # line 5
        batch = self.streams.sample(self.cfg.batch_size)
        posterior = self.encoder(context)
        noise = self.streams.draw(lambda g: torch.randn(self.cfg.latent_dim, generator=g))
        z = posterior.rsample(noise)[:, None].expand(k_l, self.cfg.batch_size, -1)  # line 6
        flat = lambda t: t.reshape(-1, t.shape[-1])  # noqa: E731
        x = flat(torch.cat([self.obs_inputs(batch.obs), z], -1))
        x_fixed = x.detach()
        next_x = flat(torch.cat([self.obs_inputs(batch.next_obs), z.detach()], -1))
        action, logp, mean, log_std = sac.policy.sample(x_fixed)  # before Q's step, as PEARL
        action, logp = action[0], logp[0]
        q_loss = sac.q_loss(x, flat(batch.action), flat(batch.reward), next_x,
                            flat(batch.terminal))  # line 8
        kl = kl_standard_normal(posterior)  # line 9; summed over tasks, as PEARL's code does
        self._step(self.scale * q_loss + self.world_size * self.cfg.kl_weight * kl.sum(),
                   [self.encoder_opt, sac.q_opt], [self.encoder, sac.q])  # lines 11 and 13
        min_q = sac.min_q(x_fixed, action)
        v_loss = (sac.v(x_fixed)[0] - (min_q - logp).detach()).square().mean()
        self._step(self.scale * v_loss, [sac.v_opt], [sac.v])
        soft_update(sac.v_target, sac.v, self.cfg.tau)
        reg = sac.policy_reg(mean, log_std)
        policy_loss = (logp - min_q).mean() + reg
        self._step(self.scale * policy_loss, [sac.policy_opt], [sac.policy])  # line 12
        self.steps += 1
        return {"critic_loss": q_loss.item(), "v_loss": v_loss.item(), "kl": kl.mean().item(),
                "policy_loss": policy_loss.item(), "policy_reg": reg.item(),
                "entropy": -logp.mean().item(),
                "loss": q_loss.item() + v_loss.item() + policy_loss.item()}
