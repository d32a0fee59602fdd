"""Contract tests of the stage-2 methods on tiny data: updates run, losses fall on a fixed
batch, save -> load is identical, and gradients reach exactly the networks they should."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from mtbrl.algos.contextual_bcq import ContextualBCQ
from mtbrl.algos.distill import MBMLDistill, TeacherStack
from mtbrl.algos.bcq import BCQ
from mtbrl.algos.ensembles import PredictionEnsemble, Relabeller
from mtbrl.algos.pearl import BatchPEARL
from mtbrl.algos.policy import Students
from mtbrl.config import (BCQConfig, ContextualBCQConfig, DistillConfig, EnsembleConfig,
                          PEARLConfig)
from mtbrl.data import MultiTaskBatch, TaskBatch

from learning import SEED, check

OBS, ACT, K = 4, 2, 3


def tiny_batches(n=64, seed=SEED) -> MultiTaskBatch:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(K):
        obs = rng.normal(size=(n, OBS)).astype(np.float32)
        act = rng.uniform(-1, 1, (n, ACT)).astype(np.float32)
        rew = (obs[:, 0] * (k + 1) - act[:, 0]).astype(np.float32)
        out.append(TaskBatch(obs, act, rew, obs + 0.1 * rng.normal(size=obs.shape), np.zeros(n)))
    return MultiTaskBatch(out)


class Fixed:
    """Make every draw of a method repeat: its generators are reset before each step."""

    def __init__(self, algo):
        self.algo = algo
        self.states = algo.streams.state_dict()

    def step(self):
        self.algo.streams.load_state_dict(self.states)
        torch.manual_seed(0)
        return self.algo.train_step()


def distill(variant="full", **cfg_kw):
    torch.manual_seed(SEED)
    batches = tiny_batches()
    teachers = [BCQ(OBS, ACT, 1.0, BCQConfig(actor_hidden=(16,), critic_hidden=(16,),
                                             vae_hidden=(16,))) for _ in range(K)]
    ensembles = [PredictionEnsemble(OBS, ACT, "reward", EnsembleConfig(members=3, hidden=(8,)))
                 for _ in range(K)]
    cfg = DistillConfig(latent_dim=3, encoder_hidden=(16,), q_hidden=(32,), g_hidden=(32,),
                        xi_hidden=(32,), batch_size=32, context_size=8, full_context_size=16,
                        nr_contexts=3, reward_threshold=10.0, lr=1e-3, **cfg_kw)
    students = Students(OBS, ACT, 1.0, cfg)
    return MBMLDistill(students, TeacherStack(teachers), batches, cfg, variant, seed=SEED,
                       relabeller=Relabeller(ensembles))


def contextual(**cfg_kw):
    cfg = ContextualBCQConfig(critic_hidden=(32,), vae_hidden=(32,), actor_hidden=(32,),
                              context_size=16, **cfg_kw)
    torch.manual_seed(SEED)
    return ContextualBCQ(OBS, ACT, 1.0, BCQConfig(batch_size=32, lr=1e-3), cfg, 3, (16,),
                         tiny_batches(), seed=SEED)


def pearl():
    torch.manual_seed(SEED)
    return BatchPEARL(OBS, ACT, 1.0, PEARLConfig(latent_dim=3, hidden=(32,), context_size=16,
                                                   batch_size=32), (16,), tiny_batches(),
                      seed=SEED, lr=1e-3)


METHODS = {"full": lambda: distill("full"), "no_relabelling": lambda: distill("no_relabelling"),
           "no_triplet": lambda: distill("no_triplet"), "neither": lambda: distill("neither"),
           "contextual_bcq": contextual, "pearl": pearl}
FALLING = {"full": "loss", "no_relabelling": "q_loss", "no_triplet": "loss", "neither": "loss",
           "contextual_bcq": "critic_loss", "pearl": "critic_loss"}


@pytest.mark.learning
@pytest.mark.parametrize("method", list(METHODS))
def test_update_runs_and_loss_falls_on_a_fixed_batch(method):
    fixed = Fixed(METHODS[method]())
    first = fixed.step()
    assert all(np.isfinite(v) for v in first.values())
    for _ in range(300):  # 150 left PEARL's critic at 0.69x its first loss on seed 0: the edge
        last = fixed.step()
    key = FALLING[method]
    check(f"{method} {key} after 300 steps / 0.7 first", last[key], 0.7 * first[key])


@pytest.mark.parametrize("method", list(METHODS))
def test_save_load_is_identical(method, tmp_path):
    algo = METHODS[method]()
    for _ in range(3):
        algo.train_step()
    torch.save(algo.state_dict(), tmp_path / "state.pt")
    clone = METHODS[method]()
    clone.load_state_dict(torch.load(tmp_path / "state.pt", weights_only=False))
    torch.manual_seed(1)
    a = algo.train_step()
    torch.manual_seed(1)
    b = clone.train_step()
    assert a == b
    for p, q in zip(algo.model.parameters(), clone.model.parameters()):
        torch.testing.assert_close(p, q, rtol=0, atol=0)
    obs = np.zeros(OBS, np.float32)
    z = torch.zeros(algo.policy().infer(torch.zeros(0, 0)).mean.shape[-1])
    torch.manual_seed(2)
    act_a = algo.policy().act(obs, z)
    torch.manual_seed(2)
    act_b = clone.policy().act(obs, z)
    np.testing.assert_array_equal(act_a, act_b)


def test_contextual_bcq_encoder_learns_from_the_td_loss():
    algo = contextual()
    assert not algo.cfg.vae_trains_encoder  # Alg. 7 line 14: the TD loss is the only path to phi
    before = [p.detach().clone() for p in algo.encoder.parameters()]
    algo.train_step()
    moved = [not torch.equal(b, p) for b, p in zip(before, algo.encoder.parameters())]
    assert all(moved), "every encoder tensor is updated by the TD loss of a real train_step"


@pytest.mark.parametrize("vae_trains_encoder", [False, True])
def test_contextual_bcq_draws_its_own_batch_and_steps_the_vae_before_the_critic(
        vae_trains_encoder, monkeypatch):
    """contextual_bcq.batch_size per task (the official in_mdp_batch_size), not the teachers'
    BCQ batch; the critic's loss is computed after the VAE's step, as BCQ does."""
    algo = contextual(batch_size=24, vae_trains_encoder=vae_trains_encoder)  # teachers' batch: 32
    sizes, vae_steps, critic_after = [], [], []
    sample, vae_step, critic_loss = algo.streams.sample, algo.bcq.vae_opt.step, algo.bcq.critic_loss
    monkeypatch.setattr(algo.streams, "sample", lambda n: sizes.append(n) or sample(n))
    monkeypatch.setattr(algo.bcq.vae_opt, "step", lambda: vae_steps.append(1) or vae_step())
    monkeypatch.setattr(algo.bcq, "critic_loss",
                        lambda *a: critic_after.append(len(vae_steps)) or critic_loss(*a))
    before = [p.detach().clone() for p in algo.encoder.parameters()]
    metrics = algo.train_step()
    assert sizes == [24, 16]  # per task: the mini-batch, then the context
    assert critic_after == [1] and len(vae_steps) == 1
    assert all(np.isfinite(v) for v in metrics.values())
    assert all(not torch.equal(b, p) for b, p in zip(before, algo.encoder.parameters()))


def test_pearl_runs_pearls_sac_two_q_a_value_network_and_its_target():
    """Batch PEARL's SAC is PEARL's: Q1, Q2 and V with a target V (no target Q, no temperature);
    Q's target is reward_scale * r + gamma (1 - d) V'(s', z); V' follows V at rate tau; the
    policy loss carries the 1e-3 regularisers of mu and log sigma."""
    algo = pearl()
    sac, cfg = algo.sac, algo.cfg
    assert (sac.q.members, sac.v.members, sac.v_target.members) == (2, 1, 1)
    assert not hasattr(sac, "log_alpha") and not hasattr(sac, "critic_target")
    for p, q in zip(sac.v.parameters(), sac.v_target.parameters()):
        assert p is not q
        torch.testing.assert_close(p, q, rtol=0, atol=0)
    algo.train_step()  # V and V' apart
    states = algo.streams.state_dict()
    context = algo.streams.sample(cfg.context_size).context()  # the draws of train_step
    batch = algo.streams.sample(cfg.batch_size)
    noise = algo.streams.draw(lambda g: torch.randn(cfg.latent_dim, generator=g))
    with torch.no_grad():
        z = algo.encoder(context).rsample(noise)[:, None].expand(K, cfg.batch_size, -1)
        flat = lambda t: t.reshape(-1, t.shape[-1])  # noqa: E731
        x, nx = flat(torch.cat([batch.obs, z], -1)), flat(torch.cat([batch.next_obs, z], -1))
        target = (cfg.reward_scale * flat(batch.reward)
                  + cfg.gamma * (1 - flat(batch.terminal)) * sac.v_target(nx)[0])
        expected = sum(((q - target) ** 2).mean() for q in sac.q(x, flat(batch.action)))
        v_target_before = [p.clone() for p in sac.v_target.parameters()]
    algo.streams.load_state_dict(states)
    metrics = algo.train_step()
    assert metrics["critic_loss"] == pytest.approx(expected.item(), rel=1e-5)
    for before, v, vt in zip(v_target_before, sac.v.parameters(), sac.v_target.parameters()):
        torch.testing.assert_close(vt, before.lerp(v, cfg.tau))
    assert cfg.policy_mean_reg == cfg.policy_log_std_reg == 1e-3 and metrics["policy_reg"] > 0
    assert metrics["v_loss"] >= 0 and np.isfinite(metrics["policy_loss"])


def test_full_model_g_and_xi_do_not_push_gradients_into_z():
    algo = distill("full")
    students = algo.students
    # in the real losses of a step (Eq. 14-16): L_G and L_xi give the encoder no gradient, L_Q does
    posterior, _, _ = algo._relabelled_context()
    losses = algo._distillation_losses(posterior)
    params = list(students.encoder.parameters())
    gx = torch.autograd.grad((losses["g"] + losses["xi"]).sum(), params, retain_graph=True,
                             allow_unused=True)
    assert all(g is None or torch.all(g == 0) for g in gx)
    gq = torch.autograd.grad(losses["q"].sum(), params, allow_unused=True)
    assert any(g is not None and g.abs().sum() > 0 for g in gq)


def test_compile_option_compiles_the_step_networks_in_place_and_no_copy_of_them():
    """distill.compile: the networks of the step are compiled where they are (checkpoint keys
    unchanged); the policy handed to evaluation is a plain copy (no compiled code to pickle)."""
    algo, plain = distill("full", compile=True), distill("full")
    nets = [algo.students.encoder.net, algo.students.q, algo.students.g, algo.students.xi,
            algo.teachers.q1, algo.teachers.decoder, algo.teachers.perturb, algo.relabeller.reward]
    assert all(net._compiled_call_impl is not None for net in nets)
    assert all(m._compiled_call_impl is None for m in plain.students.modules())
    assert all(m._compiled_call_impl is None for m in algo.policy().modules())
    assert list(algo.state_dict()["students"]) == list(plain.state_dict()["students"])


def test_full_logs_the_acceptance_of_every_task():
    """Per step, per task i, the fraction of the other tasks' context transitions that i's ensembles
    accept (the official num_selected_trans_other_tasks as a fraction), and into the epoch's rows."""
    import dataclasses

    from mtbrl.algos.distill import ACCEPTED_PER_TASK
    from mtbrl.pipeline.results import epoch_rows

    algo = distill("full")
    states = algo.streams.state_dict()
    nc, d = algo.cfg.context_size, OBS + ACT
    ctx = algo._gathered_context(nc)[:, 0].reshape(K * nc, -1)  # the context the step will draw
    obs, act, nxt = ctx[:, :OBS], ctx[:, OBS:d], ctx[:, d + 1:]
    threshold = algo.relabeller.reward(obs, act)[1].median().item()  # accepts about half
    algo.cfg = dataclasses.replace(algo.cfg, reward_threshold=threshold)
    accepted = algo.relabeller(obs, act, nxt, threshold)[2].reshape(K, K, nc)
    expected = [accepted[i][torch.arange(K) != i].float().mean().item() for i in range(K)]
    algo.streams.load_state_dict(states)
    metrics = algo.train_step()
    got = [metrics[f"{ACCEPTED_PER_TASK}{i}"] for i in range(K)]
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    assert 0 < np.mean(got) < 1
    np.testing.assert_allclose(np.mean(got), metrics["accepted_frac"], rtol=1e-6)
    row, = epoch_rows({}, "stage2", {"epoch": 0}, metrics, None)
    np.testing.assert_allclose(row["accepted_frac_per_task"], got)


def test_precision_auto_is_bf16_only_where_the_device_multiplies_bf16_natively(monkeypatch):
    """`vae_precision: auto` (the quickstart's Contextual BCQ) is bf16 on a device with native
    bf16 and fp32 elsewhere, resolved when the VAE is built; the distillation step's autocast
    follows the same rule; any other word is one clear error."""
    from mtbrl.errors import ConfigError
    from mtbrl.nets import device as dev

    cpu = torch.device("cpu")
    for native, expected in ((False, "fp32"), (True, "bf16")):
        monkeypatch.setattr(dev, "native_bf16", lambda d, n=native: n)
        assert contextual(vae_precision="auto").bcq.vae.precision == expected
        assert dev.resolve_precision("auto", cpu) == expected
        assert isinstance(dev.autocast(cpu, "auto"), torch.autocast) == native
        assert dev.resolve_precision("fp32", cpu) == "fp32" and dev.resolve_precision("bf16", cpu) == "bf16"
    monkeypatch.undo()
    here = any(getattr(torch.cpu, n, lambda: False)() for n in ("_is_amx_tile_supported",
                                                                "_is_avx512_bf16_supported"))
    assert dev.native_bf16(cpu) == here
    assert contextual(vae_precision="auto").bcq.vae.precision == ("bf16" if here else "fp32")
    with pytest.raises(ConfigError, match="precision must be fp32, bf16 or auto, got 'half'"):
        dev.resolve_precision("half", cpu)


def test_a_resume_keeps_the_precision_its_checkpoint_ran_with(monkeypatch, tmp_path):
    """"auto" is resolved where a run starts (bf16 on a bf16-native device); a checkpoint holds
    what it resolved to, so a resume where "auto" resolves otherwise continues with the
    checkpoint's numerics: the distillation step's autocast and BCQ's (Contextual BCQ's) VAE."""
    from mtbrl.nets import device as dev

    def resumed(build, state, native):
        monkeypatch.setattr(dev, "native_bf16", lambda d, n=native: n)
        algo = build()
        torch.save(state, tmp_path / "state.pt")
        algo.load_state_dict(torch.load(tmp_path / "state.pt", weights_only=True))
        return algo

    for build, where in ((lambda: distill(precision="auto"), lambda a: a.precision),
                         (lambda: contextual(vae_precision="auto"), lambda a: a.bcq.vae.precision)):
        for native, ran in ((True, "bf16"), (False, "fp32")):
            monkeypatch.setattr(dev, "native_bf16", lambda d, n=native: n)
            started = build()
            started.train_step()
            assert where(started) == ran
            state = copy.deepcopy(started.state_dict())
            torch.manual_seed(1)
            going_on = started.train_step()  # the run as it went on where it started
            moved = resumed(build, state, not native)  # resumed where "auto" is the other
            assert where(moved) == ran
            torch.manual_seed(1)
            assert moved.train_step() == going_on
    older = {k: v for k, v in state.items() if k != "bcq"}  # a checkpoint before the key
    older["bcq"] = {k: v for k, v in state["bcq"].items() if k != "vae_precision"}
    assert resumed(lambda: contextual(vae_precision="auto"), older, True).bcq.vae.precision == "bf16"


def test_vae_precision_bf16_runs_the_vae_in_bf16_and_only_the_vae():
    """`contextual_bcq.vae_precision: bf16` reaches Contextual BCQ's VAE: its outputs stay fp32 and
    near the fp32 VAE's with the same weights, but are computed in bf16 (they differ); the critics
    and the perturbation network are untouched; a VAE pickled before the option acts in fp32."""
    import pickle

    algo = contextual(vae_precision="bf16")
    vae = algo.bcq.vae
    assert vae.precision == "bf16" and contextual().bcq.vae.precision == "fp32"
    cond, act = torch.randn(64, OBS + 3), torch.rand(64, ACT)  # cond = (s, z), z of 3 dimensions
    nu = torch.randn(64, vae.latent_dim).clamp(-0.5, 0.5)
    low = vae.decode(cond, nu)
    full = copy.deepcopy(vae)
    full.precision = "fp32"
    high = full.decode(cond, nu)
    assert low.dtype == torch.float32 and 0 < (low - high).abs().max() < 0.05
    assert vae.loss(cond, act).dtype == torch.float32
    algo.train_step()
    assert all(p.dtype == torch.float32 for p in algo.model.parameters())
    old = pickle.loads(pickle.dumps(full))
    del old.__dict__["precision"]  # as unpickled from a file written before the option
    assert torch.equal(old.decode(cond, nu), high)
