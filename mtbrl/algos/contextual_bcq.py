"""Alg. 7 (Eq. 19-21): Contextual BCQ, the baseline that trains BCQ end to end with the task
encoder. Every BCQ network reads (s, z); the TD loss also trains the encoder (line 14); the VAE
loss reaches it only with `vae_trains_encoder` (the official code's choice, off by default).
Each step draws `batch_size` transitions per task (the official in_mdp_batch_size, 128, its own
setting, not the teachers' BCQ batch) and, as BCQ, steps the VAE before the critics' TD loss is
computed (the target's candidates come from the updated VAE), then the perturbation network.

It is the BCQ of algos/bcq.py with cond = (s, z), plus the encoder of nets/context.py. With
`cfg.standardise`, s (in cond) and the encoder's transitions are standardised as the full
model's (algos/policy.py, Students), so the two compare on the same inputs.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from mtbrl.algos.base import DataParallel, Stage2Base
from mtbrl.algos.bcq import BCQ, select_action
from mtbrl.algos.policy import EncoderPolicy
from mtbrl.config import BCQConfig, ContextualBCQConfig
from mtbrl.data import MultiTaskBatch
from mtbrl.nets import ContextEncoder, adam, identity_where_missing, standardiser


class ContextualBCQPolicy(EncoderPolicy):
    """The ContextPolicy of Contextual BCQ: q_psi for z, Eq. 17-style selection with Q1(s, a, z)."""

    def __init__(self, encoder: ContextEncoder, bcq: BCQ, obs_inputs: nn.Module):
        super().__init__()
        self.encoder, self.bcq, self.obs_inputs = encoder, bcq, obs_inputs
        self.networks = nn.ModuleList([bcq.actor, bcq.critic, bcq.vae])  # moved with the policy

    def __setstate__(self, state: dict) -> None:
        super().__setstate__(state)
        identity_where_missing(self, "obs_inputs")

    @torch.no_grad()
    def act(self, obs: np.ndarray, z: torch.Tensor) -> np.ndarray:
        obs_t, z_t = self.inputs(obs, z)
        cond = torch.cat([self.obs_inputs(obs_t), z_t], -1).reshape(1, 1, -1)
        b = self.bcq
        action = select_action(b.q1, b.vae.sample, b.actor, cond, b.cfg.n_candidates)
        return action.reshape(-1).cpu().numpy()


class ContextualBCQ(Stage2Base):
    """`train_step() -> metrics` over the local tasks; data-parallel like algos/distill.py."""

    def __init__(self, obs_dim: int, act_dim: int, max_action: float, bcq_cfg: BCQConfig,
                 cfg: ContextualBCQConfig, latent_dim: int, encoder_hidden: Sequence[int],
                 batches: MultiTaskBatch, seed: int, parallel: DataParallel | None = None,
                 device: torch.device | str = "cpu"):
        bcq_cfg = dataclasses.replace(bcq_cfg, actor_hidden=cfg.actor_hidden,
                                      critic_hidden=cfg.critic_hidden, vae_hidden=cfg.vae_hidden,
                                      vae_precision=cfg.vae_precision)
        super().__init__(batches, parallel, seed, device)
        torch.manual_seed(seed)
        self.encoder = ContextEncoder(2 * obs_dim + act_dim + 1, latent_dim, encoder_hidden,
                                      device=self.device, standardise=cfg.standardise)
        self.obs_inputs = standardiser(obs_dim, cfg.standardise, self.device)
        self.fit_standardisers(self.encoder, self.obs_inputs)
        self.bcq = BCQ(obs_dim, act_dim, max_action, bcq_cfg, cond_dim=obs_dim + latent_dim,
                       device=self.device)
        self.encoder_opt = adam(self.encoder.parameters(), bcq_cfg.lr)
        self.cfg = cfg
        self.scale = self.parallel.mean_scale  # losses averaged over all K tasks

    @property
    def model(self) -> nn.Module:
        return nn.ModuleList([self.encoder, self.bcq.actor, self.bcq.critic, self.bcq.vae,
                              self.bcq.actor_target, self.bcq.critic_target, self.obs_inputs])

    def policy(self, device: torch.device | str = "cpu") -> ContextualBCQPolicy:
        """A copy on `device` of what acts: the encoder, the critics, the VAE and xi."""
        return ContextualBCQPolicy(copy.deepcopy(self.encoder).to(device),
                                   self.bcq.acting_copy(device),
                                   copy.deepcopy(self.obs_inputs).to(device)).eval()

    def _stateful(self) -> dict:
        return {"bcq": self.bcq, "encoder": self.encoder, "encoder_opt": self.encoder_opt,
                "obs_inputs": self.obs_inputs}

    def train_step(self) -> dict[str, float]:
        bcq, k_l = self.bcq, len(self.local)
        obs, act, rew, nxt, term = self.streams.sample(self.cfg.batch_size)
        context = self.streams.sample(self.cfg.context_size).context()
        noise = self.streams.draw(lambda g: torch.randn(self.encoder.latent_dim, generator=g))
        z = self.encoder(context).rsample(noise)  # line 7, (K_l, L)
        zz = z[:, None].expand(k_l, obs.shape[1], -1)
        flat = lambda t: t.reshape(-1, t.shape[-1])  # noqa: E731
        cond = flat(torch.cat([self.obs_inputs(obs), zz], -1))
        cond_fixed = cond.detach()
        next_cond = flat(torch.cat([self.obs_inputs(nxt), zz.detach()], -1))
        into_encoder = self.cfg.vae_trains_encoder
        vae_loss = bcq.vae.loss(cond if into_encoder else cond_fixed, flat(act))
        # the VAE steps first; with into_encoder its gradient on the encoder waits in .grad for
        # the TD loss's, one encoder step on both (synced once, with the critics')
        self._step(vae_loss, [bcq.vae_opt], [bcq.vae], self.scale,
                   zero=[bcq.vae_opt, self.encoder_opt], retain_graph=into_encoder)
        critic_loss = bcq.critic_loss(cond, flat(act), flat(rew), next_cond, flat(term))  # Eq. 20
        self._step(critic_loss, [bcq.critic_opt, self.encoder_opt], [bcq.critic, self.encoder],
                   self.scale, zero=[bcq.critic_opt])
        actor_loss = bcq.actor_loss(cond_fixed)  # Eq. 21
        self._step(actor_loss, [bcq.actor_opt], [bcq.actor], self.scale)
        bcq.update_targets()
        self.steps += 1
        return {"vae_loss": vae_loss.item(), "critic_loss": critic_loss.item(),
                "actor_loss": actor_loss.item(), "loss": (vae_loss + critic_loss + actor_loss).item()}
