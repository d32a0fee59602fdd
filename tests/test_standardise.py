"""Input standardisation of the stage-2 methods (`distill.standardise`,
`contextual_bcq.standardise`): the networks read standardised states, the statistics weigh every
task the same and leave the actions alone, and Q_D folded for transfer is the same function."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mtbrl.algos.base import DataParallel
from mtbrl.algos.bcq import BCQ
from mtbrl.algos.contextual_bcq import ContextualBCQ
from mtbrl.algos.distill import MBMLDistill, TeacherStack
from mtbrl.algos.ensembles import PredictionEnsemble, Relabeller
from mtbrl.algos.policy import Students
from mtbrl.algos.pearl import BatchPEARL
from mtbrl.config import BCQConfig, ContextualBCQConfig, DistillConfig, EnsembleConfig, PEARLConfig
from mtbrl.data import MultiTaskBatch, TaskBatch
from mtbrl.nets import MLP, Standardiser, fold_into_first_layer

OBS, ACT, K, SHIFT, SCALE = 4, 2, 3, 5.0, 3.0


SIZES = (32, 64, 128)  # unequal: per-task weighting differs from pooling every transition


def far_batches(sizes=SIZES) -> MultiTaskBatch:
    """K tasks whose states sit far from N(0, 1): mean SHIFT + 3k, std SCALE (task k)."""
    rng = np.random.default_rng(0)
    out = []
    for k, n in enumerate(sizes):
        obs = (SHIFT + 3 * k + SCALE * rng.normal(size=(n, OBS))).astype(np.float32)
        act = rng.uniform(-1, 1, (n, ACT)).astype(np.float32)
        out.append(TaskBatch(obs, act, (10 * act[:, 0]).astype(np.float32), obs + 1.0, np.zeros(n)))
    return MultiTaskBatch(out)


def full_model(standardise: bool, batches: MultiTaskBatch | None = None,
               parallel: DataParallel | None = None) -> MBMLDistill:
    torch.manual_seed(0)
    bcq_cfg = BCQConfig(actor_hidden=(16,), critic_hidden=(16,), vae_hidden=(16,))
    cfg = DistillConfig(latent_dim=3, encoder_hidden=(16,), q_hidden=(16,), g_hidden=(16,),
                        xi_hidden=(16,), batch_size=32, context_size=8, reward_threshold=10.0,
                        standardise=standardise)
    ensembles = [PredictionEnsemble(OBS, ACT, "reward", EnsembleConfig(members=2, hidden=(8,)))
                 for _ in range(K)]
    batches = batches or far_batches()
    k = len(batches)
    return MBMLDistill(Students(OBS, ACT, 1.0, cfg),
                       TeacherStack([BCQ(OBS, ACT, 1.0, bcq_cfg) for _ in range(k)]),
                       batches, cfg, "full", seed=0, relabeller=Relabeller(ensembles[:k]),
                       parallel=parallel)


def contextual_bcq(standardise: bool) -> ContextualBCQ:
    torch.manual_seed(0)
    cfg = ContextualBCQConfig(critic_hidden=(16,), vae_hidden=(16,), actor_hidden=(16,),
                              context_size=16, batch_size=32, standardise=standardise)
    return ContextualBCQ(OBS, ACT, 1.0, BCQConfig(), cfg, 3, (16,), far_batches(), seed=0)


def pearl(standardise: bool) -> BatchPEARL:
    torch.manual_seed(0)
    cfg = PEARLConfig(latent_dim=3, hidden=(16,), context_size=16, batch_size=32,
                      standardise=standardise)
    return BatchPEARL(OBS, ACT, 1.0, cfg, (16,), far_batches(), seed=0)


def first_layer_inputs(modules: dict, step) -> dict:
    """name -> every input the first Linear of modules[name] saw during `step()`."""
    seen = {name: [] for name in modules}
    hooks = [m.layers[0].register_forward_pre_hook(lambda _, args, name=name: seen[name].append(
        args[0].detach().reshape(-1, args[0].shape[-1]))) for name, m in modules.items()]
    step()
    for h in hooks:
        h.remove()
    return {name: torch.cat(xs) for name, xs in seen.items()}


def state_columns(x: torch.Tensor) -> torch.Tensor:
    return x[:, :OBS]


@pytest.mark.parametrize("standardise", [True, False])
def test_full_model_networks_read_standardised_states(standardise):
    algo = full_model(standardise)
    s = algo.students
    nets = {"q_phi": s.encoder.net, "Q_D": s.q, "G_D": s.g, "xi_D": s.xi}
    assert_centred(first_layer_inputs(nets, algo.train_step), standardise)
    # and the policy Alg. 5 runs: Eq. 17's candidates, perturbations and choice
    policy = algo.policy()
    obs = np.full(OBS, SHIFT + 3, np.float32)
    nets = {"Q_D": policy.q, "G_D": policy.g, "xi_D": policy.xi}
    seen = first_layer_inputs(nets, lambda: policy.act(obs, torch.zeros(3)))
    for name, x in seen.items():
        assert (state_columns(x).abs().max().item() < 1.5) == standardise, name


def assert_centred(seen: dict, standardise: bool) -> None:
    for name, x in seen.items():
        states = state_columns(x)
        centred = states.mean().abs().item() < 0.5 and abs(states.std().item() - 1) < 0.3
        assert centred == standardise, (name, states.mean().item(), states.std().item())


@pytest.mark.parametrize("standardise", [True, False])
def test_contextual_bcq_networks_read_standardised_states(standardise):
    algo = contextual_bcq(standardise)
    # the online networks read s, the targets (the TD target's candidates and values) read s'
    nets = {"encoder": algo.encoder.net, "vae": algo.bcq.vae.encoder, "actor": algo.bcq.actor.net,
            "actor_target": algo.bcq.actor_target.net, "critic_target": algo.bcq.critic_target}
    assert_centred(first_layer_inputs(nets, algo.train_step), standardise)
    # the policy handed to evaluation standardises as training did
    obs = np.full(OBS, SHIFT + 3, np.float32)
    policy = algo.policy()
    seen = first_layer_inputs({"actor": policy.bcq.actor.net},
                              lambda: policy.act(obs, torch.zeros(3)))
    assert (seen["actor"][:, :OBS].abs().max().item() < 1.0) == standardise


@pytest.mark.parametrize("standardise", [True, False])
def test_pearl_networks_read_standardised_states(standardise):
    algo = pearl(standardise)
    nets = {"encoder": algo.encoder.net, "policy": algo.sac.policy.net}
    assert_centred(first_layer_inputs(nets, algo.train_step), standardise)


def test_any_split_of_the_tasks_over_workers_gets_the_same_statistics():
    """Worker 0 owns tasks [0, 2], worker 1 task [1]: each contributes its own tasks' moments,
    and the all-gather (pipeline/distributed.py, emulated here) hands every worker all K."""
    batches, seen = far_batches(), {}

    def recording(t):
        seen["all"] = t
        return t

    whole = full_model(True, batches, DataParallel(list(range(K)), K, gather=recording))
    everything = seen["all"]  # (K, 2, D): every task's moments, in task order
    for tasks in ([0, 2], [1]):
        def gather(t, tasks=tasks):
            torch.testing.assert_close(t, everything[tasks])  # this worker's share
            return everything

        part = MultiTaskBatch([batches.batches[i] for i in tasks])
        worker = full_model(True, part, DataParallel(tasks, K, 2, gather=gather))
        for a, b in zip(worker.input_statistics(), whole.input_statistics()):
            torch.testing.assert_close(a, b, rtol=0, atol=0)
        torch.testing.assert_close(worker.students.obs_inputs.mean, whole.students.obs_inputs.mean)


def test_policies_pickled_before_standardisation_still_load(tmp_path):
    """A policy file written before the standardisers existed (no `inputs` / `obs_inputs`
    attributes) loads and acts as the identity-standardised policy it was."""
    for algo in (full_model(False), contextual_bcq(False), pearl(False)):
        policy = algo.policy()
        for module in policy.modules():
            for name in ("inputs", "obs_inputs"):
                module._modules.pop(name, None)
        torch.save(policy, tmp_path / "policy.pt")
        loaded = torch.load(tmp_path / "policy.pt", weights_only=False)
        context = torch.ones(5, 2 * OBS + ACT + 1)
        z = loaded.infer(context).mean
        torch.testing.assert_close(z, algo.policy().infer(context).mean)
        torch.manual_seed(0)
        a = loaded.act(np.zeros(OBS, np.float32), z)
        torch.manual_seed(0)
        b = algo.policy().act(np.zeros(OBS, np.float32), z)
        np.testing.assert_array_equal(a, b)


def test_statistics_weigh_every_task_the_same_and_leave_actions_alone():
    algo = full_model(True)
    stats = algo.input_statistics()
    per_task = torch.stack([b.obs.mean(0) for b in algo.batches.batches])
    torch.testing.assert_close(stats.obs_mean, per_task.mean(0))
    d = OBS
    assert torch.all(stats.context_mean[d:d + ACT] == 0) and torch.all(stats.context_std[d:d + ACT] == 1)
    torch.testing.assert_close(stats.context_mean[:d], stats.obs_mean)
    torch.testing.assert_close(stats.context_mean[-d:], stats.obs_mean + 1.0)
    assert abs(stats.context_std[d + ACT].item() - 10 / np.sqrt(3)) < 1.0  # reward 10 U(-1, 1)
    # per task, not pooled: pooling would pull the mean towards the largest task (k = 2)
    pooled = torch.cat([b.obs for b in algo.batches.batches]).mean(0)
    assert torch.all((pooled - stats.obs_mean) > 0.5)
    # the statistics travel with the students' state_dict (a checkpoint restores them)
    clone = full_model(False).students.__class__(OBS, ACT, 1.0, algo.cfg)
    clone.load_state_dict(algo.students.state_dict())
    torch.testing.assert_close(clone.obs_inputs.mean, stats.obs_mean)


def test_folded_q_d_is_the_same_function_of_raw_states():
    algo = full_model(True)
    s = algo.students
    obs, act, z = 5 + 3 * torch.randn(7, OBS), torch.rand(7, ACT), torch.randn(7, 3)
    torch.testing.assert_close(s.raw_value_net()(obs, act, z), s.value(obs, act, z))
    net, st = MLP(OBS + 1, (8,), 1), Standardiser(OBS)
    x, y = torch.randn(5, OBS), torch.randn(5, 1)
    torch.testing.assert_close(fold_into_first_layer(net, st)(x, y), net(x, y))  # identity stats
    st.fit(torch.ones(OBS), torch.tensor([2.0, 0.0, 1.0, 0.5]))  # a constant dim: std 1
    assert st.std[1] == 1.0
    torch.testing.assert_close(fold_into_first_layer(net, st)(x, y), net(st(x), y))
