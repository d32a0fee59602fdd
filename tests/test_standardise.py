"""Input standardisation of the stage-2 methods (`distill.standardise`,
`contextual_bcq.standardise`): the networks read standardised states, the statistics weigh every
task the same and leave the actions alone, and Q_D folded for transfer is the same function."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mtbrl.algos.bcq import BCQ
from mtbrl.algos.contextual_bcq import ContextualBCQ
from mtbrl.algos.distill import MBMLDistill, TeacherStack
from mtbrl.algos.ensembles import PredictionEnsemble, Relabeller
from mtbrl.algos.policy import Students
from mtbrl.config import BCQConfig, ContextualBCQConfig, DistillConfig, EnsembleConfig
from mtbrl.data import MultiTaskBatch, TaskBatch
from mtbrl.nets import MLP, Standardiser, fold_into_first_layer

OBS, ACT, K, SHIFT, SCALE = 4, 2, 3, 5.0, 3.0


def far_batches(n=64) -> MultiTaskBatch:
    """K tasks whose states sit far from N(0, 1): mean SHIFT + k, std SCALE (task k)."""
    rng = np.random.default_rng(0)
    out = []
    for k in range(K):
        obs = (SHIFT + k + SCALE * rng.normal(size=(n, OBS))).astype(np.float32)
        act = rng.uniform(-1, 1, (n, ACT)).astype(np.float32)
        out.append(TaskBatch(obs, act, (10 * act[:, 0]).astype(np.float32), obs + 1.0, np.zeros(n)))
    return MultiTaskBatch(out)


def full_model(standardise: bool) -> MBMLDistill:
    torch.manual_seed(0)
    bcq_cfg = BCQConfig(actor_hidden=(16,), critic_hidden=(16,), vae_hidden=(16,))
    cfg = DistillConfig(latent_dim=3, encoder_hidden=(16,), q_hidden=(16,), g_hidden=(16,),
                        xi_hidden=(16,), batch_size=32, context_size=8, reward_threshold=10.0,
                        standardise=standardise)
    ensembles = [PredictionEnsemble(OBS, ACT, "reward", EnsembleConfig(members=2, hidden=(8,)))
                 for _ in range(K)]
    return MBMLDistill(Students(OBS, ACT, 1.0, cfg),
                       TeacherStack([BCQ(OBS, ACT, 1.0, bcq_cfg) for _ in range(K)]),
                       far_batches(), cfg, "full", seed=0, relabeller=Relabeller(ensembles))


def contextual_bcq(standardise: bool) -> ContextualBCQ:
    torch.manual_seed(0)
    cfg = ContextualBCQConfig(critic_hidden=(16,), vae_hidden=(16,), actor_hidden=(16,),
                              context_size=16, batch_size=32, standardise=standardise)
    return ContextualBCQ(OBS, ACT, 1.0, BCQConfig(), cfg, 3, (16,), far_batches(), seed=0)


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
    seen = first_layer_inputs({"q_phi": s.encoder.net, "Q_D": s.q, "G_D": s.g, "xi_D": s.xi},
                              algo.train_step)
    for name, x in seen.items():
        states = state_columns(x)
        centred = states.mean().abs().item() < 0.5 and abs(states.std().item() - 1) < 0.3
        assert centred == standardise, (name, states.mean().item(), states.std().item())


@pytest.mark.parametrize("standardise", [True, False])
def test_contextual_bcq_networks_read_standardised_states(standardise):
    algo = contextual_bcq(standardise)
    nets = {"encoder": algo.encoder.net, "vae": algo.bcq.vae.encoder, "actor": algo.bcq.actor.net}
    seen = first_layer_inputs(nets, algo.train_step)
    for name, x in seen.items():
        states = state_columns(x)
        centred = states.mean().abs().item() < 0.5 and abs(states.std().item() - 1) < 0.3
        assert centred == standardise, (name, states.mean().item(), states.std().item())
    # the policy handed to evaluation standardises as training did
    obs = np.full(OBS, SHIFT + 1, np.float32)
    policy = algo.policy()
    seen = first_layer_inputs({"actor": policy.bcq.actor.net},
                              lambda: policy.act(obs, torch.zeros(3)))
    assert (seen["actor"][:, :OBS].abs().max().item() < 1.0) == standardise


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
