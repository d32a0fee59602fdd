"""Alg. 4: distil K BCQ teachers into one task-conditioned policy with a task inference module.

One `train_step` covers every (local) task: context sampling, relabelling through the reward
(and next-state) ensembles (Alg. 3), the triplet loss (Eq. 13), and the distillation losses of
Q_D, G_D and xi_D (Eq. 14-16) with z stopped before G_D and xi_D. The ablations of Sec. 5.2
("no_relabelling", "no_triplet", "neither") are the same step with parts switched off.

The step is written for data parallelism: each worker owns some tasks (their batches, teachers
and ensembles); raw context transitions are all-gathered through `gather`, every random draw
of task i comes from task i's own generator, and losses are normalised by the global K, so any
split of the tasks over workers computes the same gradients.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import nn

from mtbrl.algos.bcq import BCQ
from mtbrl.algos.ensembles import Relabeller
from mtbrl.algos.policy import Students
from mtbrl.algos.triplet import hardest_pair_triplet, relabelled_triplet
from mtbrl.config import DistillConfig
from mtbrl.data import MultiTaskBatch, TaskStreams
from mtbrl.nets import (EnsembleMLP, Gaussian, adam, concat_ensembles, kl_standard_normal,
                        product_of_gaussians)

VARIANTS = ("full", "no_relabelling", "no_triplet", "neither")
# train_step's metrics "accepted_frac_task_<i>": the fraction of the other tasks' context transitions
# that task i's ensembles accepted this step (the official num_selected_trans_other_tasks / their number)
ACCEPTED_PER_TASK = "accepted_frac_task_"


class TeacherStack(nn.Module):
    """Frozen Q1_i, G_i (decoder) and xi_i of K teachers, each a K-member batched module."""

    def __init__(self, teachers: Sequence[BCQ]):
        super().__init__()
        first = teachers[0]
        self.max_action, self.latent_dim = first.actor.max_action, first.vae.latent_dim
        self.q1 = EnsembleMLP.stack([t.critic.member(2 * m) for t in teachers
                                     for m in range(t.members)])
        self.decoder = concat_ensembles([t.vae.decoder for t in teachers])
        self.perturb = concat_ensembles([t.actor.net for t in teachers])
        self.requires_grad_(False)

    def targets(self, obs: torch.Tensor, action: torch.Tensor, nu: torch.Tensor):
        """(Q1_i(s, a), a_hat = G_i(s, nu), unscaled xi_i(s, a_hat)) for inputs (K, N, .)."""
        q = self.q1(obs, action)
        a_hat = self.max_action * torch.tanh(self.decoder(obs, nu))
        xi = self.max_action * torch.tanh(self.perturb(obs, a_hat))
        return q, a_hat, xi


def _identity(t: torch.Tensor) -> torch.Tensor:
    return t


class MBMLDistill:
    """The full model and its ablations: `train_step() -> metrics`, `state_dict`, `load_state_dict`."""

    def __init__(self, students: Students, teachers: TeacherStack, batches: MultiTaskBatch,
                 cfg: DistillConfig, variant: str, local_tasks: Sequence[int], n_tasks: int,
                 seed: int, relabeller: Relabeller | None = None, world_size: int = 1,
                 gather: Callable[[torch.Tensor], torch.Tensor] = _identity,
                 grad_sync: Callable[[list[torch.Tensor]], None] | None = None):
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
        if variant in ("full", "no_triplet") and relabeller is None:
            raise ValueError(f"variant {variant!r} needs the reward ensembles (a Relabeller)")
        self.students, self.teachers, self.batches = students, teachers, batches
        self.cfg, self.variant, self.relabeller = cfg, variant, relabeller
        self.local = list(local_tasks)
        self.k, self.world_size = n_tasks, world_size
        self.gather, self.grad_sync = gather, grad_sync
        self.streams = TaskStreams(batches, self.local, seed)
        self.opt = adam(students.parameters(), cfg.lr)
        self.steps = 0

    @property
    def model(self) -> nn.Module:
        """The trainable networks (what data parallelism keeps identical across workers)."""
        return self.students

    def policy(self) -> Students:
        """The multi-task policy for Alg. 5 (a copy: training may go on meanwhile)."""
        import copy

        return copy.deepcopy(self.students).eval()

    def _gathered_context(self, n: int, sets: int = 1) -> torch.Tensor:
        """Every task's context sets, (K, sets, n, D): sampled by the task's owner, then gathered."""
        own = self.streams.sample(n * sets).context().reshape(len(self.local), sets, n, -1)
        return self.gather(own)

    # -- one step -----------------------------------------------------------------------------
    def train_step(self, apply: bool = True) -> dict[str, float]:
        """One gradient step on every local task; with apply=False the gradients stay in .grad."""
        cfg = self.cfg
        precision = torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.precision == "bf16")
        with precision:
            if self.variant == "no_relabelling":
                posterior, triplet, extra = self._no_relabelling_context()
            elif self.variant == "neither":
                n = cfg.full_context_size
                ctx = self.streams.sample(n).context().reshape(len(self.local), n, -1)
                posterior, triplet, extra = self.students.encoder(ctx), None, {}
            else:
                posterior, triplet, extra = self._relabelled_context()
            losses = self._distillation_losses(posterior)
        k, local_scale = self.k, self.world_size  # gradients are averaged over workers
        total = (losses["q"] + losses["g"] + losses["xi"]).sum() / k
        kl = kl_standard_normal(posterior).float()
        total = total + cfg.beta * (kl.sum() if cfg.kl_reduction == "sum" else kl.sum() / k)
        if triplet is not None:
            total = total + triplet
        self.opt.zero_grad(set_to_none=True)
        (total * local_scale).backward()
        if self.grad_sync is not None:
            self.grad_sync([p.grad for p in self.students.parameters()])
        if apply:
            self.opt.step()
            self.steps += 1
        metrics = {"loss": total.item(), "q_loss": losses["q"].mean().item(),
                   "g_loss": losses["g"].mean().item(), "xi_loss": losses["xi"].mean().item(),
                   "kl": kl.mean().item(), **extra}
        if triplet is not None:
            metrics["triplet_loss"] = triplet.item()
        return metrics

    def _relabelled_context(self) -> tuple[Gaussian, torch.Tensor | None, dict]:
        """Alg. 4 lines 3-13: own context + up to N_context relabelled ones; Eq. 13."""
        cfg, kl_ = self.cfg, len(self.local)
        nc = cfg.context_size
        ctx = self._gathered_context(nc)[:, 0]  # (K, Nc, D)
        d_obs, d_act = self.batches.obs_dim, self.batches.act_dim
        obs, act = ctx[..., :d_obs], ctx[..., d_obs:d_obs + d_act]
        nxt = ctx[..., d_obs + d_act + 1:]
        flat = lambda t: t.reshape(-1, t.shape[-1])  # noqa: E731
        reward, new_next, accepted = self.relabeller(
            flat(obs), flat(act), flat(nxt), cfg.reward_threshold, cfg.next_state_threshold)
        accepted = accepted.reshape(kl_, self.k, nc).clone()
        accepted[torch.arange(kl_), torch.tensor(self.local)] = False  # j != i
        relabelled = torch.cat([obs.expand(kl_, -1, -1, -1), act.expand(kl_, -1, -1, -1),
                                reward.reshape(kl_, self.k, nc, 1),
                                new_next.reshape(kl_, self.k, nc, d_obs)], dim=-1)
        # line 6: c~_i, N_context drawn uniformly among the accepted (fewer if fewer passed)
        scores = self.streams.draw(lambda g: torch.rand(self.k * nc, generator=g))
        scores = torch.where(accepted.reshape(kl_, -1), scores, torch.full_like(scores, -1.0))
        top = scores.topk(min(nc, self.k * nc), dim=1)
        selected = torch.zeros_like(scores, dtype=torch.bool).scatter_(1, top.indices, top.values >= 0)
        selected = selected.reshape(kl_, self.k, nc)
        enc = self.students.encoder
        own_f = enc.factors(ctx)  # (K, Nc, L)
        rel_f = enc.factors(relabelled)  # (K_l, K, Nc, L)
        mine = torch.tensor(self.local)
        # lines 11-12: q(z | {c_i, c~_i})
        mean = torch.cat([own_f.mean[mine], rel_f.mean.flatten(1, 2)], dim=1)
        var = torch.cat([own_f.var[mine], rel_f.var.flatten(1, 2)], dim=1)
        mask = torch.cat([torch.ones(kl_, nc, dtype=torch.bool), selected.flatten(1)], dim=1)
        posterior = product_of_gaussians(mean, var, mask)
        extra = {"accepted_frac": accepted.float().sum().item() / (kl_ * (self.k - 1) * nc),
                 "relabelled_context": selected.float().sum(dim=(1, 2)).mean().item()}
        per_task = self.gather(accepted.float().sum(dim=(1, 2)) / ((self.k - 1) * nc))  # (K,)
        extra.update({f"{ACCEPTED_PER_TASK}{i}": v for i, v in enumerate(per_task.tolist())})
        if self.variant == "no_triplet":
            return posterior, None, extra
        anchors = accepted if cfg.triplet_anchor == "accepted" else selected
        ranks = self.streams.draw(lambda g: torch.rand(self.k, nc, generator=g)).argsort(-1).argsort(-1)
        triplet = relabelled_triplet(own_f, rel_f, anchors, ranks, mine, cfg.margin).sum() / self.k
        return posterior, triplet, extra

    def _no_relabelling_context(self) -> tuple[Gaussian, torch.Tensor, dict]:
        """Ablation: K x N posteriors of candidate contexts, hardest-pair triplet mining (SPEC)."""
        cfg = self.cfg
        ctx = self._gathered_context(cfg.full_context_size, sets=cfg.nr_contexts)
        posteriors = self.students.encoder(ctx)  # (K, N, L)
        mine = torch.tensor(self.local)
        triplet = hardest_pair_triplet(posteriors, mine, cfg.margin).sum()
        pick = self.streams.draw(lambda g: torch.randint(cfg.nr_contexts, (), generator=g))
        chosen = Gaussian(posteriors.mean[mine, pick], posteriors.var[mine, pick])
        return chosen, triplet, {}

    def _distillation_losses(self, posterior: Gaussian) -> dict[str, torch.Tensor]:
        """Eq. 14-16 per local task (K_l,): z into Q_D, stop-gradient z into G_D and xi_D."""
        cfg, kl_ = self.cfg, len(self.local)
        n = cfg.batch_size
        b = self.streams.sample(n)
        obs, act = b.obs.reshape(kl_, n, -1), b.action.reshape(kl_, n, -1)
        noise = self.streams.draw(lambda g: torch.randn(posterior.mean.shape[-1], generator=g))
        z = posterior.rsample(noise)
        nu = self.streams.draw(lambda g: torch.randn(n, self.teachers.latent_dim, generator=g))
        nu = nu.clamp(-0.5, 0.5)
        with torch.no_grad():
            q_t, a_hat, xi_t = self.teachers.targets(obs, act, nu)
        zz = z[:, None].expand(kl_, n, -1)
        s = self.students
        q_s = s.q(obs, act, zz)
        g_s = s.generate(obs, nu, zz.detach())
        xi_s = s.perturbation(obs, a_hat, zz.detach())
        return {"q": (q_t - q_s).float().square().mean(dim=(1, 2)),
                "g": (a_hat - g_s).float().square().sum(-1).mean(-1),
                "xi": (xi_t - xi_s).float().square().sum(-1).mean(-1)}

    def state_dict(self) -> dict:
        return {"students": self.students.state_dict(), "opt": self.opt.state_dict(),
                "generators": self.streams.state_dict(),
                "steps": self.steps}

    def load_state_dict(self, state: dict) -> None:
        self.students.load_state_dict(state["students"])
        self.opt.load_state_dict(state["opt"])
        self.streams.load_state_dict(state["generators"])
        self.steps = int(state["steps"])
