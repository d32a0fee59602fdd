"""Batch-Constrained deep Q-learning (Fujimoto et al. 2019), the Stage 1 teacher of each task.

As the reference implementation (sfujim/BCQ) with the paper's lr 3e-4 (appendix C.1):
a perturbation actor xi, twin critics with the soft-clipped double-Q target over sampled
candidates, and a conditional VAE G whose latent is clipped when sampling (SPEC.md, Stage 1).

`members` teachers (one per task) can live in one object, every network a batched ensemble and
every tensor (M, B, .); losses are summed over members, so each member learns as it would alone.
"""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from mtbrl.config import BCQConfig
from mtbrl.data import Transitions
from mtbrl.nets import ConditionalVAE, EnsembleMLP, adam, module_device, soft_update

NETWORKS = ("actor", "actor_target", "critic", "critic_target", "vae")
OPTIMISERS = ("actor_opt", "critic_opt", "vae_opt")


def _lead(t: torch.Tensor) -> torch.Tensor:
    return t.unsqueeze(0) if t.dim() == 2 else t


class Perturbation(nn.Module):
    """xi(s, a): the action a moved by at most phi * max_action, clamped to the action box."""

    def __init__(self, in_dim: int, act_dim: int, hidden: tuple[int, ...], max_action: float,
                 phi: float, members: int = 1, device: torch.device | str | None = None):
        super().__init__()
        self.net = EnsembleMLP(members, in_dim + act_dim, hidden, act_dim, device=device)
        self.max_action, self.phi = max_action, phi

    def unscaled(self, cond: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """max_action * tanh(net): what xi_D imitates (applied as a + phi * output)."""
        return self.max_action * torch.tanh(self.net(cond, action))

    def forward(self, cond: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return (action + self.phi * self.unscaled(cond, action)).clamp(-self.max_action,
                                                                        self.max_action)


def soft_clipped_double_q(q: torch.Tensor, lmbda: float, dim: int = 1) -> torch.Tensor:
    """lambda * min(Q1, Q2) + (1 - lambda) * max(Q1, Q2) over the twin dim (Eq. 20)."""
    return lmbda * q.amin(dim) + (1 - lmbda) * q.amax(dim)


def select_action(q1, decoder_sample, perturb, cond: torch.Tensor, n: int) -> torch.Tensor:
    """Eq. 17 / appendix B: n candidates per state, perturbed, the argmax of Q1.

    cond (M, B, d) -> actions (M, B, act_dim)."""
    rep = cond.repeat_interleave(n, dim=-2)
    cand = perturb(rep, decoder_sample(rep))
    q = q1(rep, cand).reshape(*cond.shape[:-1], n)
    best = q.argmax(dim=-1, keepdim=True)
    cand = cand.reshape(*cond.shape[:-1], n, cand.shape[-1])
    return cand.gather(-2, best.unsqueeze(-1).expand(*best.shape, cand.shape[-1])).squeeze(-2)


class BCQ:
    """BCQ teacher(s): `update(batch) -> metrics`, `act(obs)`, `state_dict`, `load_state_dict`."""

    def __init__(self, obs_dim: int, act_dim: int, max_action: float, cfg: BCQConfig,
                 cond_dim: int | None = None, members: int = 1, device: str | torch.device = "cpu"):
        """`cond_dim` is what the networks read besides the action (default: the state)."""
        self.cfg, self.members, self.act_dim = cfg, members, act_dim
        device = torch.device(device)
        cond_dim = obs_dim if cond_dim is None else cond_dim
        self.actor = Perturbation(cond_dim, act_dim, cfg.actor_hidden, max_action, cfg.phi,
                                  members, device)
        self.actor_target = copy.deepcopy(self.actor)
        # critics 2m and 2m+1 are member m's twins
        self.critic = EnsembleMLP(2 * members, cond_dim + act_dim, cfg.critic_hidden, 1, device=device)
        self.critic_target = copy.deepcopy(self.critic)
        self.vae = ConditionalVAE(cond_dim, act_dim, 2 * act_dim, cfg.vae_hidden, max_action,
                                  members=members, device=device, precision=cfg.vae_precision)
        self.actor_opt = adam(self.actor.parameters(), cfg.lr)
        self.critic_opt = adam(self.critic.parameters(), cfg.lr)
        self.vae_opt = adam(self.vae.parameters(), cfg.lr)
        self.steps = 0

    @property
    def device(self) -> torch.device:
        """Where the networks are (a policy wrapping them may have moved them)."""
        return module_device(self.actor)

    def acting_copy(self, device: torch.device | str = "cpu") -> "BCQ":
        """The networks that act (perturbation, critics, VAE) copied to `device`, without
        targets or optimisers: what a policy evaluated by Alg. 5 carries."""
        agent = copy.copy(self)
        for name in ("actor", "critic", "vae"):
            setattr(agent, name, copy.deepcopy(getattr(self, name)).to(device).eval())
        agent.actor_target = agent.critic_target = None
        agent.actor_opt = agent.critic_opt = agent.vae_opt = None
        return agent

    def twin_q(self, net: nn.Module, cond: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """(M, B, .) -> both critics of every member, (M, 2, B, 1)."""
        x = torch.cat([_lead(cond), _lead(action)], dim=-1).repeat_interleave(2, dim=0)
        return net(x).view(self.members, 2, *x.shape[1:-1], 1)

    def q1(self, cond: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.twin_q(self.critic, cond, action)[:, 0]

    def td_target(self, reward, next_cond, terminal) -> torch.Tensor:
        """y = r + gamma (1 - terminal) max over n candidates of the soft-clipped double Q."""
        with torch.no_grad():
            n = self.cfg.n_candidates
            rep = _lead(next_cond).repeat_interleave(n, dim=-2)
            cand = self.actor_target(rep, self.vae.sample(rep))
            q = soft_clipped_double_q(self.twin_q(self.critic_target, rep, cand), self.cfg.lmbda)
            best = q.reshape(self.members, -1, n).max(dim=-1, keepdim=True).values
            return _lead(reward) + self.cfg.gamma * (1 - _lead(terminal)) * best

    def critic_loss(self, cond, action, reward, next_cond, terminal) -> torch.Tensor:
        """Mean squared error to y of both critics, summed over critics and members."""
        target = self.td_target(reward, next_cond, terminal).unsqueeze(1)
        return (self.twin_q(self.critic, cond, action) - target).square().mean(dim=(2, 3)).sum()

    def actor_loss(self, cond: torch.Tensor) -> torch.Tensor:
        """-Q1(s, xi(s, a)) for VAE-sampled a: the perturbation seeks value near the data."""
        cond = _lead(cond)
        with torch.no_grad():
            sampled = self.vae.sample(cond)
        return -self.q1(cond, self.actor(cond, sampled)).mean(dim=(1, 2)).sum()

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
        b = Transitions(*map(_lead, batch.to(self.device)))
        vae_loss = self.vae.loss(b.obs, b.action)
        self._step(self.vae_opt, vae_loss)
        critic_loss = self.critic_loss(b.obs, b.action, b.reward, b.next_obs, b.terminal)
        self._step(self.critic_opt, critic_loss)
        actor_loss = self.actor_loss(b.obs)
        self._step(self.actor_opt, actor_loss)
        self.update_targets()
        m = self.members
        return {"vae_loss": vae_loss.item() / m, "critic_loss": critic_loss.item() / m,
                "actor_loss": actor_loss.item() / m}

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """obs (M, d) -> actions (M, act_dim); a lone teacher also takes (d,) -> (act_dim,)."""
        obs = np.asarray(obs)
        cond = torch.as_tensor(obs, dtype=torch.float32, device=self.device).reshape(self.members, 1, -1)
        action = select_action(self.q1, self.vae.sample, self.actor, cond, self.cfg.n_candidates)
        return action.reshape(*obs.shape[:-1], self.act_dim).cpu().numpy()

    def state_dict(self, optimisers: bool = True) -> dict:
        names = NETWORKS + (OPTIMISERS if optimisers else ())
        return {**{n: getattr(self, n).state_dict() for n in names}, "steps": self.steps,
                "vae_precision": self.vae.precision}

    def load_state_dict(self, state: dict) -> None:
        """Networks always; optimisers when the state has them (a finished artifact has not).
        The VAE's precision is the state's as it ran ("auto" resolved where it was written), so a
        resume on hardware that resolves "auto" otherwise continues with the same numerics."""
        for name in NETWORKS + tuple(o for o in OPTIMISERS if o in state):
            getattr(self, name).load_state_dict(state[name])
        self.steps = int(state["steps"])
        self.vae.precision = state.get("vae_precision", self.vae.precision)  # older: as built

    def member_state(self, m: int) -> dict:
        """Member m's networks as the state of a lone (1-member) BCQ."""
        def part(net: nn.Module, twin: bool) -> dict:
            lo, hi = (2 * m, 2 * m + 2) if twin else (m, m + 1)
            return {k: v[lo:hi].clone() for k, v in net.state_dict().items()}

        return {"actor": part(self.actor, False), "actor_target": part(self.actor_target, False),
                "critic": part(self.critic, True), "critic_target": part(self.critic_target, True),
                "vae": part(self.vae, False), "steps": self.steps,
                "vae_precision": self.vae.precision}
