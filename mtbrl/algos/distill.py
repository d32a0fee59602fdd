"""Alg. 4: distil K BCQ teachers into one task-conditioned policy with a task inference module.

One `train_step` covers every (local) task: context sampling, relabelling through the reward
(and next-state) ensembles (Alg. 3), the triplet loss (Eq. 13), and the distillation losses of
Q_D, G_D and xi_D (Eq. 14-16) with z stopped before G_D and xi_D. The ablations of Sec. 5.2
("no_relabelling", "no_triplet", "neither") are the same step with the parts that
mtbrl/methods.py's table of variants switches off.

The step is written for data parallelism: each worker owns some tasks (their batches, teachers
and ensembles); raw context transitions are all-gathered through `parallel.gather`, every random
draw of task i comes from task i's own generator, and losses are normalised by the global K, so
any split of the tasks over workers computes the same gradients (algos/base.py, DataParallel).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence

import torch
from torch import nn

from mtbrl.algos.base import DataParallel, Stage2Base
from mtbrl.algos.bcq import BCQ
from mtbrl.algos.ensembles import Relabeller
from mtbrl.algos.policy import Students
from mtbrl.algos.triplet import DISTANCES, FORMS, hardest_pair_triplet, relabelled_triplet
from mtbrl.config import DistillConfig
from mtbrl.data import MultiTaskBatch
from mtbrl.methods import DISTILL_VARIANTS
from mtbrl.nets import (EnsembleMLP, Gaussian, adam, autocast, concat_ensembles,
                        kl_standard_normal, module_device, product_of_gaussians, resolve_precision)

VARIANTS = tuple(DISTILL_VARIANTS)
# train_step's metrics "accepted_frac_task_<i>": the fraction of the other tasks' context transitions
# that task i's ensembles accepted this step (the official num_selected_trans_other_tasks / their number)
ACCEPTED_PER_TASK = "accepted_frac_task_"


def cosine_lr(lr: float, step: int, total: int) -> float:
    """The cosine schedule's rate at 0-based `step` of `total`: `lr` at step 0, 0 at `total`."""
    return 0.5 * lr * (1.0 + math.cos(math.pi * min(step, total) / total))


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


class MBMLDistill(Stage2Base):
    """The full model and its ablations: `train_step() -> metrics`, `state_dict`, `load_state_dict`.
    Everything runs on the students' device (teachers, ensembles and batches are put there)."""

    def __init__(self, students: Students, teachers: TeacherStack, batches: MultiTaskBatch,
                 cfg: DistillConfig, variant: str, seed: int, relabeller: Relabeller | None = None,
                 parallel: DataParallel | None = None, total_steps: int | None = None):
        if variant not in DISTILL_VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
        if cfg.lr_schedule == "cosine" and not total_steps:
            raise ValueError("lr_schedule 'cosine' needs the run's total_steps")
        self.total_steps = total_steps
        self.spec = DISTILL_VARIANTS[variant]
        if self.spec.relabelling and relabeller is None:
            raise ValueError(f"variant {variant!r} needs the reward ensembles (a Relabeller)")
        super().__init__(batches, parallel, seed, module_device(students))
        self.students, self.teachers = students, teachers.to(self.device)
        self.relabeller = None if relabeller is None else relabeller.to(self.device)
        self.cfg, self.variant = cfg, variant
        self.k = self.parallel.n_tasks
        self.mine = torch.tensor(self.local, device=self.device)
        self.fit_standardisers(students.encoder, students.obs_inputs)
        self.opt = adam(students.parameters(), cfg.lr)
        # "auto" resolved once, here; a checkpoint's own precision replaces it (load_state_dict)
        self.precision = resolve_precision(cfg.precision, self.device)
        if cfg.compile:
            self._compile()

    def _compile(self) -> None:
        """torch.compile every network of the step in place (their state_dict keys stay; copies,
        such as `policy()`'s, and pickles drop the compiled code and run eagerly)."""
        nets = [self.students.encoder.net, self.students.q, self.students.g, self.students.xi,
                self.teachers.q1, self.teachers.decoder, self.teachers.perturb]
        if self.relabeller is not None:
            nets += [m for m in (self.relabeller.reward, self.relabeller.next_state) if m is not None]
        for net in nets:
            net.compile()

    @property
    def model(self) -> nn.Module:
        """The trainable networks (what data parallelism keeps identical across workers)."""
        return self.students

    def policy(self, device: torch.device | str = "cpu") -> Students:
        """The multi-task policy for Alg. 5 on `device` (a copy: training may go on meanwhile)."""
        return copy.deepcopy(self.students).to(device).eval()

    def _stateful(self) -> dict:
        return {"students": self.students, "opt": self.opt}

    def state_dict(self) -> dict:
        return {**super().state_dict(), "precision": self.precision}

    def load_state_dict(self, state: dict) -> None:
        """As Stage2Base's, and the step's precision as the checkpoint's run had it: a resume
        where "auto" resolves otherwise (bf16-native or not) continues with the same numerics."""
        super().load_state_dict(state)
        self.precision = state.get("precision", self.precision)  # older checkpoints: as resolved

    def _gathered_context(self, n: int, sets: int = 1) -> torch.Tensor:
        """Every task's context sets, (K, sets, n, D): sampled by the task's owner, then gathered."""
        own = self.streams.sample(n * sets).context().reshape(len(self.local), sets, n, -1)
        return self.parallel.gather(own)

    # -- one step -----------------------------------------------------------------------------
    def train_step(self, apply: bool = True) -> dict[str, float]:
        """One gradient step on every local task; with apply=False the gradients stay in .grad."""
        cfg, spec = self.cfg, self.spec
        with autocast(self.device, self.precision):
            if spec.triplet == "hardest_pair":
                posterior, triplet, extra = self._candidate_contexts()
            elif not spec.relabelling:
                n = getattr(cfg, spec.context)
                ctx = self.streams.sample(n).context().reshape(len(self.local), n, -1)
                posterior, triplet, extra = self.students.encoder(ctx), None, {}
            else:
                posterior, triplet, extra = self._relabelled_context()
            losses = self._distillation_losses(posterior)
        k = self.k
        total = (losses["q"] + losses["g"] + losses["xi"]).sum() / k
        kl = kl_standard_normal(posterior).float()
        total = total + cfg.beta * (kl.sum() if cfg.kl_reduction == "sum" else kl.sum() / k)
        if triplet is not None:
            total = total + triplet
        self.opt.zero_grad(set_to_none=True)
        # `total` is this worker's share of the global loss
        self.parallel.backward(total, self.students.parameters(), self.parallel.sum_scale)
        if apply:
            if cfg.lr_schedule == "cosine":  # a function of the step count: a resume goes on
                for group in self.opt.param_groups:
                    group["lr"] = cosine_lr(cfg.lr, self.steps, self.total_steps)
            self.opt.step()
            self.steps += 1
        metrics = {"loss": total.item(), "q_loss": losses["q"].mean().item(),
                   "g_loss": losses["g"].mean().item(), "xi_loss": losses["xi"].mean().item(),
                   "kl": kl.mean().item()}
        for name, (t, divisor) in extra.items():
            if t.dim():  # one value per task: ACCEPTED_PER_TASK + i
                metrics.update({f"{name}{i}": v / divisor for i, v in enumerate(t.tolist())})
            else:
                metrics[name] = t.item() / divisor
        if triplet is not None:
            metrics["triplet_loss"] = triplet.item()
        return metrics

    def _relabelled_context(self) -> tuple[Gaussian, torch.Tensor | None, dict]:
        """Alg. 4 lines 3-13: own context + up to N_context relabelled ones; Eq. 13."""
        cfg, kl_ = self.cfg, len(self.local)
        nc = getattr(cfg, self.spec.context)
        ctx = self._gathered_context(nc)[:, 0]  # (K, Nc, D)
        d_obs, d_act = self.batches.obs_dim, self.batches.act_dim
        obs, act = ctx[..., :d_obs], ctx[..., d_obs:d_obs + d_act]
        nxt = ctx[..., d_obs + d_act + 1:]
        flat = lambda t: t.reshape(-1, t.shape[-1])  # noqa: E731
        reward, new_next, accepted = self.relabeller(
            flat(obs), flat(act), flat(nxt), cfg.reward_threshold, cfg.next_state_threshold)
        accepted = accepted.reshape(kl_, self.k, nc).clone()
        accepted[torch.arange(kl_, device=self.device), self.mine] = False  # j != i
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
        mine = self.mine
        # lines 11-12: q(z | {c_i, c~_i})
        mean = torch.cat([own_f.mean[mine], rel_f.mean.flatten(1, 2)], dim=1)
        var = torch.cat([own_f.var[mine], rel_f.var.flatten(1, 2)], dim=1)
        mask = torch.cat([torch.ones(kl_, nc, dtype=torch.bool, device=self.device),
                          selected.flatten(1)], dim=1)
        posterior = product_of_gaussians(mean, var, mask)
        # metrics as (tensor, divisor): read after the step, so a GPU is not waited for mid-step;
        # a (K,) tensor is one metric per task, its name followed by the task's index
        per_task = self.parallel.gather(accepted.float().sum(dim=(1, 2)) / ((self.k - 1) * nc))
        extra = {"accepted_frac": (accepted.float().sum(), kl_ * (self.k - 1) * nc),
                 "relabelled_context": (selected.float().sum(dim=(1, 2)).mean(), 1),
                 ACCEPTED_PER_TASK: (per_task, 1)}
        if self.spec.triplet is None:
            return posterior, None, extra
        anchors = accepted if cfg.triplet_anchor == "accepted" else selected
        ranks = self.streams.draw(lambda g: torch.rand(self.k, nc, generator=g)).argsort(-1).argsort(-1)
        triplet = relabelled_triplet(own_f, rel_f, anchors, ranks, mine, cfg.margin,
                                     DISTANCES[cfg.triplet_distance],
                                     FORMS[cfg.triplet_form]).sum() / self.k
        return posterior, triplet, extra

    def _candidate_contexts(self) -> tuple[Gaussian, torch.Tensor, dict]:
        """"No relabelling": K x N posteriors of candidate contexts, hardest-pair triplet mining
        (SPEC), one candidate per task kept as its posterior."""
        cfg, spec = self.cfg, self.spec
        sets = getattr(cfg, spec.context_sets)
        ctx = self._gathered_context(getattr(cfg, spec.context), sets=sets)
        posteriors = self.students.encoder(ctx)  # (K, N, L)
        mine = self.mine
        distance, form = DISTANCES[cfg.triplet_distance], FORMS[cfg.triplet_form]
        triplet = hardest_pair_triplet(posteriors, mine, cfg.margin, distance, form).sum()
        pick = self.streams.draw(lambda g: torch.randint(sets, (), generator=g))
        chosen = Gaussian(posteriors.mean[mine, pick], posteriors.var[mine, pick])
        return chosen, triplet, {}

    def _distillation_losses(self, posterior: Gaussian) -> dict[str, torch.Tensor]:
        """Eq. 14-16 per local task (K_l,): z into Q_D, stop-gradient z into G_D and xi_D (with
        `policy_z: mean` the posterior mean there, the noise still drawn: the same streams)."""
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
        zp = zz if cfg.policy_z == "sample" else posterior.mean[:, None].expand(kl_, n, -1)
        s = self.students
        q_s = s.value(obs, act, zz)
        g_s = s.generate(obs, nu, zp.detach())
        xi_s = s.perturbation(obs, a_hat, zp.detach())
        return {"q": (q_t - q_s).float().square().mean(dim=(1, 2)),
                "g": (a_hat - g_s).float().square().sum(-1).mean(-1),
                "xi": (xi_t - xi_s).float().square().sum(-1).mean(-1)}

