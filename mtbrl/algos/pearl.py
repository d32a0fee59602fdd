"""Alg. 6: PEARL in the batch setting. SAC (algos/sac.py) on (s, z) with the context encoder;
context and RL batch are both sampled from each task's fixed batch. The critic loss and the KL
term train the encoder (line 11); the actor sees z without gradient."""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from mtbrl.algos.base import DataParallel, Stage2Base
from mtbrl.algos.policy import EncoderPolicy
from mtbrl.algos.sac import SAC
from mtbrl.config import PEARLConfig, SACConfig
from mtbrl.data import MultiTaskBatch, Transitions
from mtbrl.nets import ContextEncoder, adam, kl_standard_normal


class PEARLPolicy(EncoderPolicy):
    """The ContextPolicy of PEARL: the SAC policy's mean action on (s, z)."""

    def __init__(self, encoder: ContextEncoder, sac: SAC):
        super().__init__()
        self.encoder, self.policy = encoder, sac.policy

    @torch.no_grad()
    def act(self, obs: np.ndarray, z: torch.Tensor) -> np.ndarray:
        x = torch.cat(self.inputs(obs, z), -1)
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
                                      device=self.device)
        sac_cfg = SACConfig(policy_hidden=cfg.hidden, q_hidden=cfg.hidden, lr=lr,
                            batch_size=cfg.batch_size, reward_scale=cfg.reward_scale)
        self.sac = SAC(obs_dim + cfg.latent_dim, act_dim, max_action, sac_cfg, device=self.device)
        self.sac.grad_sync = self.parallel.grad_sync
        self.encoder_opt = adam(self.encoder.parameters(), lr)
        self.cfg, self.n_tasks = cfg, self.parallel.n_tasks
        self.scale = self.parallel.mean_scale
        self.world_size = self.parallel.sum_scale

    @property
    def model(self) -> nn.Module:
        return nn.ModuleList([self.encoder, self.sac.policy, self.sac.critic, self.sac.critic_target])

    def policy(self, device: torch.device | str = "cpu") -> PEARLPolicy:
        """A copy on `device` of what acts: the encoder and the SAC policy."""
        return copy.deepcopy(PEARLPolicy(self.encoder, self.sac)).to(device).eval()

    def _stateful(self) -> dict:
        return {"sac": self.sac, "encoder": self.encoder, "encoder_opt": self.encoder_opt}

    def train_step(self) -> dict[str, float]:
        k_l = len(self.local)
        context = self.streams.sample(self.cfg.context_size).context()  # line 5
        batch = self.streams.sample(self.cfg.batch_size)
        posterior = self.encoder(context)
        noise = self.streams.draw(lambda g: torch.randn(self.cfg.latent_dim, generator=g))
        z = posterior.rsample(noise)[:, None].expand(k_l, self.cfg.batch_size, -1)  # line 6
        flat = lambda t: t.reshape(-1, t.shape[-1])  # noqa: E731
        aug = Transitions(flat(torch.cat([batch.obs, z], -1)), flat(batch.action), flat(batch.reward),
                          flat(torch.cat([batch.next_obs, z.detach()], -1)), flat(batch.terminal))
        critic_loss = self.sac.critic_loss(aug)  # line 8
        kl = kl_standard_normal(posterior)  # line 9; summed over tasks, as PEARL's code does
        loss = self.scale * critic_loss + self.world_size * self.cfg.kl_weight * kl.sum()
        self.encoder_opt.zero_grad(set_to_none=True)
        self.sac.critic_opt.zero_grad(set_to_none=True)
        loss.backward()  # lines 11 and 13: encoder and critics
        self.parallel.sync(self.encoder.parameters())
        self.parallel.sync(self.sac.critic.parameters())
        self.encoder_opt.step()
        self.sac.critic_opt.step()
        metrics = self.sac.step_policy(aug.obs.detach(), scale=self.scale)  # line 12
        self.steps += 1
        return {"critic_loss": critic_loss.item(), "kl": kl.mean().item(),
                "loss": critic_loss.item() + metrics["policy_loss"], **metrics}
