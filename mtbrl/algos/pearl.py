"""Alg. 6: PEARL in the batch setting. SAC (algos/sac.py) on (s, z) with the context encoder;
context and RL batch are both sampled from each task's fixed batch. The critic loss and the KL
term train the encoder (line 11); the actor sees z without gradient."""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence

import numpy as np
import torch
from torch import nn

from mtbrl.algos.sac import SAC
from mtbrl.config import PEARLConfig, SACConfig
from mtbrl.data import MultiTaskBatch, TaskStreams, Transitions
from mtbrl.nets import ContextEncoder, Gaussian, adam, kl_standard_normal


class PEARLPolicy(nn.Module):
    """The ContextPolicy of PEARL: the SAC policy's mean action on (s, z)."""

    def __init__(self, encoder: ContextEncoder, sac: SAC):
        super().__init__()
        self.encoder, self.policy = encoder, sac.policy

    @torch.no_grad()
    def infer(self, context: torch.Tensor) -> Gaussian:
        return self.encoder.prior() if context.shape[0] == 0 else self.encoder(context)

    @torch.no_grad()
    def act(self, obs: np.ndarray, z: torch.Tensor) -> np.ndarray:
        x = torch.cat([torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1), z.reshape(1, -1)], -1)
        return self.policy(x, deterministic=True)[0].reshape(-1).numpy()


class BatchPEARL:
    """`train_step() -> metrics` over the local tasks; data-parallel like algos/distill.py."""

    def __init__(self, obs_dim: int, act_dim: int, max_action: float, cfg: PEARLConfig,
                 encoder_hidden: Sequence[int], batches: MultiTaskBatch, local_tasks: Sequence[int],
                 n_tasks: int, seed: int, lr: float = 3e-4, world_size: int = 1, gather=None,
                 grad_sync: Callable[[list[torch.Tensor]], None] | None = None):
        torch.manual_seed(seed)
        self.encoder = ContextEncoder(2 * obs_dim + act_dim + 1, cfg.latent_dim, encoder_hidden)
        sac_cfg = SACConfig(policy_hidden=cfg.hidden, q_hidden=cfg.hidden, lr=lr,
                            batch_size=cfg.batch_size, reward_scale=cfg.reward_scale)
        self.sac = SAC(obs_dim + cfg.latent_dim, act_dim, max_action, sac_cfg)
        self.sac.grad_sync = grad_sync
        self.encoder_opt = adam(self.encoder.parameters(), lr)
        self.cfg, self.batches, self.local, self.n_tasks = cfg, batches, list(local_tasks), n_tasks
        self.scale = len(self.local) * world_size / n_tasks
        self.world_size, self.grad_sync = world_size, grad_sync
        self.streams = TaskStreams(batches, self.local, seed)
        self.steps = 0

    @property
    def model(self) -> nn.Module:
        return nn.ModuleList([self.encoder, self.sac.policy, self.sac.critic, self.sac.critic_target])

    def policy(self) -> PEARLPolicy:
        return copy.deepcopy(PEARLPolicy(self.encoder, self.sac)).eval()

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
        if self.grad_sync is not None:
            self.grad_sync([p.grad for p in self.encoder.parameters()])
        self.sac._sync(self.sac.critic.parameters())
        self.encoder_opt.step()
        self.sac.critic_opt.step()
        metrics = self.sac.step_policy(aug.obs.detach(), scale=self.scale)  # line 12
        self.steps += 1
        return {"critic_loss": critic_loss.item(), "kl": kl.mean().item(),
                "loss": critic_loss.item() + metrics["policy_loss"], **metrics}

    def state_dict(self) -> dict:
        return {"sac": self.sac.state_dict(), "encoder": self.encoder.state_dict(),
                "encoder_opt": self.encoder_opt.state_dict(),
                "generators": self.streams.state_dict(),
                "steps": self.steps}

    def load_state_dict(self, state: dict) -> None:
        self.sac.load_state_dict(state["sac"])
        self.encoder.load_state_dict(state["encoder"])
        self.encoder_opt.load_state_dict(state["encoder_opt"])
        self.streams.load_state_dict(state["generators"])
        self.steps = int(state["steps"])
