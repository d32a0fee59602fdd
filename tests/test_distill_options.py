"""Options of the distillation that depart from the paper: `distill.policy_z`, which z the
students' G_D and xi_D are fitted at (Eq. 15-16) and every head acts with (Alg. 5), a posterior
sample (the paper's) or the posterior mean; `distill.lr_schedule`, a constant rate (the paper's)
or a cosine over the run's steps."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from test_standardise import ACT, OBS, full_model

from mtbrl.algos.distill import cosine_lr
from mtbrl.algos.policy import Students
from mtbrl.config import DistillConfig


def heads_inputs(policy_z: str):
    """One train step of a tiny full model: (the posterior, Q_D's z, G_D's z, xi_D's z)."""
    algo = full_model(standardise=False)
    algo.cfg = dataclasses.replace(algo.cfg, policy_z=policy_z)
    seen: dict = {}
    losses = algo._distillation_losses

    def record(posterior):
        seen["posterior"] = posterior
        return losses(posterior)

    algo._distillation_losses = record

    def hook(name):
        def keep(_module, args):  # the z of the head's first call (the losses')
            seen.setdefault(name, args[-1].detach().clone())
        return keep

    for name in ("q", "g", "xi"):
        getattr(algo.students, name).register_forward_pre_hook(hook(name))
    algo.train_step()
    return seen


def test_g_and_xi_read_the_posterior_mean_and_q_the_sample():
    seen = heads_inputs("mean")
    mean = seen["posterior"].mean.detach()
    assert seen["posterior"].var.min() > 0
    for head in ("g", "xi"):
        assert torch.equal(seen[head], mean[:, None].expand_as(seen[head]))
    assert not torch.allclose(seen["q"], seen["g"])  # Q_D (and the encoder) train on the sample


def test_by_default_every_head_reads_the_sample():
    seen = heads_inputs("sample")
    assert torch.equal(seen["g"], seen["q"]) and torch.equal(seen["xi"], seen["q"])
    assert not torch.allclose(seen["g"][:, 0], seen["posterior"].mean.detach())


@pytest.mark.parametrize("policy_z", ["sample", "mean"])
def test_alg5_draws_the_mean_when_the_students_act_with_it(policy_z):
    cfg = DistillConfig(latent_dim=3, encoder_hidden=(16,), q_hidden=(16,), g_hidden=(16,),
                        xi_hidden=(16,), policy_z=policy_z)
    students = Students(OBS, ACT, 1.0, cfg)
    context = torch.randn(20, 2 * OBS + ACT + 1)
    prior, posterior = students.infer(torch.zeros(0, 0)), students.infer(context)
    assert torch.equal(posterior.mean, students.encoder(context).mean.detach())
    assert torch.equal(prior.mean, torch.zeros(3))
    g = torch.Generator().manual_seed(0)
    draws = torch.stack([posterior.sample(g) for _ in range(3)])
    if policy_z == "mean":
        assert torch.equal(prior.var, torch.zeros(3)) and torch.equal(posterior.var, torch.zeros(3))
        assert torch.equal(draws, posterior.mean.expand(3, -1))
    else:
        assert torch.equal(prior.var, torch.ones(3)) and posterior.var.min() > 0
        assert draws.std(0).min() > 0


def test_students_pickled_before_the_setting_act_with_the_sample():
    students = Students(OBS, ACT, 1.0, DistillConfig(latent_dim=3, encoder_hidden=(16,),
                                                     q_hidden=(16,), g_hidden=(16,), xi_hidden=(16,)))
    del students.__dict__["policy_z"]
    students.__setstate__(students.__dict__.copy())
    assert students.policy_z == "sample" and students.infer(torch.zeros(0, 0)).var.min() == 1


def scheduled(schedule: str, total: int | None = 4):
    algo = full_model(standardise=False)
    algo.cfg, algo.total_steps = dataclasses.replace(algo.cfg, lr_schedule=schedule), total
    return algo


def test_the_cosine_schedule_runs_from_lr_to_zero_over_the_run_and_resumes_exactly(tmp_path):
    lr = full_model(standardise=False).cfg.lr
    assert [cosine_lr(lr, t, 4) for t in (0, 2, 4)] == [lr, pytest.approx(lr / 2), 0.0]
    straight, rates = scheduled("cosine"), []
    for _ in range(4):
        straight.train_step()
        rates.append(straight.opt.param_groups[0]["lr"])
    assert rates == pytest.approx([cosine_lr(lr, t, 4) for t in range(4)])
    assert rates[0] == lr and rates[-1] < 0.15 * lr
    first = scheduled("cosine")
    for _ in range(2):
        first.train_step()
    torch.save(first.state_dict(), tmp_path / "state.pt")
    resumed = scheduled("cosine")
    resumed.load_state_dict(torch.load(tmp_path / "state.pt", weights_only=True))
    for _ in range(2):
        resumed.train_step()
    for p, q in zip(straight.model.parameters(), resumed.model.parameters()):
        torch.testing.assert_close(p, q, rtol=0, atol=0)
    constant = scheduled("constant", None)
    for _ in range(2):
        constant.train_step()
    assert constant.opt.param_groups[0]["lr"] == lr


def test_the_cosine_schedule_needs_the_runs_length():
    algo = full_model(standardise=False)
    cfg = dataclasses.replace(algo.cfg, lr_schedule="cosine")
    with pytest.raises(ValueError, match="lr_schedule 'cosine' needs the run's total_steps"):
        type(algo)(algo.students, algo.teachers, algo.batches, cfg, "full", seed=0,
                   relabeller=algo.relabeller)
