"""Alg. 7 (Eq. 19-21): Contextual BCQ, the baseline that trains BCQ end to end with the task
encoder. Every BCQ network reads (s, z); the TD loss also trains the encoder (line 14); the VAE
loss reaches it only with `vae_trains_encoder` (the official code's choice, off by default).

It is the BCQ of algos/bcq.py with cond = (s, z), plus the encoder of nets/context.py.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
import torch
from torch import nn

from mtbrl.algos.bcq import BCQ, select_action
from mtbrl.config import BCQConfig, ContextualBCQConfig
from mtbrl.data import MultiTaskBatch, TaskStreams
from mtbrl.nets import ContextEncoder, Gaussian, adam


class ContextualBCQPolicy(nn.Module):
    """The ContextPolicy of Contextual BCQ: q_psi for z, Eq. 17-style selection with Q1(s, a, z)."""

    def __init__(self, encoder: ContextEncoder, bcq: BCQ):
        super().__init__()
        self.encoder, self.bcq = encoder, bcq

    @torch.no_grad()
    def infer(self, context: torch.Tensor) -> Gaussian:
        return self.encoder.prior() if context.shape[0] == 0 else self.encoder(context)

    @torch.no_grad()
    def act(self, obs: np.ndarray, z: torch.Tensor) -> np.ndarray:
        cond = torch.cat([torch.as_tensor(obs, dtype=torch.float32).reshape(1, 1, -1),
                          z.reshape(1, 1, -1)], -1)
        b = self.bcq
        return select_action(b.q1, b.vae.sample, b.actor, cond, b.cfg.n_candidates).reshape(-1).numpy()


class ContextualBCQ:
    """`train_step() -> metrics` over the local tasks; data-parallel like algos/distill.py."""

    def __init__(self, obs_dim: int, act_dim: int, max_action: float, bcq_cfg: BCQConfig,
                 cfg: ContextualBCQConfig, latent_dim: int, encoder_hidden: Sequence[int],
                 batches: MultiTaskBatch, local_tasks: Sequence[int], n_tasks: int, seed: int,
                 world_size: int = 1, gather=None,
                 grad_sync: Callable[[list[torch.Tensor]], None] | None = None):
        bcq_cfg = dataclasses.replace(bcq_cfg, actor_hidden=cfg.actor_hidden,
                                      critic_hidden=cfg.critic_hidden, vae_hidden=cfg.vae_hidden)
        torch.manual_seed(seed)
        self.encoder = ContextEncoder(2 * obs_dim + act_dim + 1, latent_dim, encoder_hidden)
        self.bcq = BCQ(obs_dim, act_dim, max_action, bcq_cfg, cond_dim=obs_dim + latent_dim)
        self.encoder_opt = adam(self.encoder.parameters(), bcq_cfg.lr)
        self.cfg, self.batches, self.local = cfg, batches, list(local_tasks)
        self.scale = len(self.local) * world_size / n_tasks  # losses averaged over all K tasks
        self.grad_sync = grad_sync
        self.streams = TaskStreams(batches, self.local, seed)
        self.steps = 0

    @property
    def model(self) -> nn.Module:
        return nn.ModuleList([self.encoder, self.bcq.actor, self.bcq.critic, self.bcq.vae,
                              self.bcq.actor_target, self.bcq.critic_target])

    def policy(self) -> ContextualBCQPolicy:
        bcq = copy.deepcopy(self.bcq)
        for name in ("actor_opt", "critic_opt", "vae_opt"):  # an evaluation needs no optimiser
            setattr(bcq, name, None)
        return ContextualBCQPolicy(copy.deepcopy(self.encoder), bcq).eval()

    def _step(self, loss: torch.Tensor, opts: list[torch.optim.Optimizer], modules) -> None:
        for opt in opts:
            opt.zero_grad(set_to_none=True)
        (loss * self.scale).backward()
        if self.grad_sync is not None:
            self.grad_sync([p.grad for m in modules for p in m.parameters()])
        for opt in opts:
            opt.step()

    def train_step(self) -> dict[str, float]:
        bcq, k_l = self.bcq, len(self.local)
        obs, act, rew, nxt, term = self.streams.sample(bcq.cfg.batch_size)
        context = self.streams.sample(self.cfg.context_size).context()
        noise = self.streams.draw(lambda g: torch.randn(self.encoder.latent_dim, generator=g))
        z = self.encoder(context).rsample(noise)  # line 7, (K_l, L)
        zz = z[:, None].expand(k_l, obs.shape[1], -1)
        flat = lambda t: t.reshape(-1, t.shape[-1])  # noqa: E731
        cond = flat(torch.cat([obs, zz], -1))
        cond_fixed = cond.detach()
        next_cond = flat(torch.cat([nxt, zz.detach()], -1))
        vae_loss = bcq.vae.loss(cond if self.cfg.vae_trains_encoder else cond_fixed, flat(act))
        critic_loss = bcq.critic_loss(cond, flat(act), flat(rew), next_cond, flat(term))  # Eq. 20
        self._step(vae_loss + critic_loss, [bcq.vae_opt, bcq.critic_opt, self.encoder_opt],
                   [bcq.vae, bcq.critic, self.encoder])
        actor_loss = bcq.actor_loss(cond_fixed)  # Eq. 21
        self._step(actor_loss, [bcq.actor_opt], [bcq.actor])
        bcq.update_targets()
        self.steps += 1
        return {"vae_loss": vae_loss.item(), "critic_loss": critic_loss.item(),
                "actor_loss": actor_loss.item(), "loss": (vae_loss + critic_loss + actor_loss).item()}

    def state_dict(self) -> dict:
        return {"bcq": self.bcq.state_dict(), "encoder": self.encoder.state_dict(),
                "encoder_opt": self.encoder_opt.state_dict(),
                "generators": self.streams.state_dict(),
                "steps": self.steps}

    def load_state_dict(self, state: dict) -> None:
        self.bcq.load_state_dict(state["bcq"])
        self.encoder.load_state_dict(state["encoder"])
        self.encoder_opt.load_state_dict(state["encoder_opt"])
        self.streams.load_state_dict(state["generators"])
        self.steps = int(state["steps"])
