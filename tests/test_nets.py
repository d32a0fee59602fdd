"""The networks' `init` option: "rlkit" is the official rlkit Mlp's initialisation (SPEC.md, "Fidelity")."""

from __future__ import annotations

import math

import pytest
import torch

from mtbrl.algos.ensembles import PredictionEnsemble
from mtbrl.algos.policy import Students
from mtbrl.config import DistillConfig, EnsembleConfig
from mtbrl.nets import MLP, EnsembleMLP


def rlkit_layers(layers, out_widths):
    """Hidden weights within 1/sqrt(output width) and spread over it, hidden biases 0.1; the last layer's
    weights and biases within 3e-3."""
    for layer, width in zip(layers[:-1], out_widths):
        bound = 1 / math.sqrt(width)
        w = layer.weight.detach()
        assert w.abs().max() <= bound and w.abs().max() > 0.9 * bound
        assert torch.all(layer.bias == 0.1)
    last = layers[-1]
    assert last.weight.abs().max() <= 3e-3 and last.bias.abs().max() <= 3e-3
    assert last.weight.abs().max() > 2e-3


def test_mlp_and_ensemble_rlkit_init():
    torch.manual_seed(0)
    # 10 -> 64 -> 300 -> 3: rlkit's bound reads the weight's size(0), the OUTPUT width (64, then 300)
    mlp = MLP(10, (64, 300), 3, init="rlkit")
    rlkit_layers(mlp.layers, (64, 300))
    assert mlp.layers[1].weight.abs().max() < 1 / math.sqrt(300) < 1 / math.sqrt(64)
    ens = EnsembleMLP(5, 10, (64, 300), 3, init="rlkit")
    rlkit_layers(ens.layers, (64, 300))
    assert not torch.equal(ens.layers[0].weight[0], ens.layers[0].weight[1])  # members differ
    default = MLP(10, (64, 300), 3)
    assert not torch.all(default.layers[0].bias == 0.1)  # "torch": nn.Linear's own
    assert default.layers[-1].weight.abs().max() > 3e-3
    with pytest.raises(ValueError, match="init must be one of"):
        MLP(10, (4,), 1, init="xavier")


def test_students_and_ensembles_take_the_init_option():
    torch.manual_seed(0)
    cfg = DistillConfig(latent_dim=3, encoder_hidden=(16, 16), q_hidden=(32,), g_hidden=(32,),
                        xi_hidden=(32,), init="rlkit")
    students = Students(4, 2, 1.0, cfg)
    rlkit_layers(students.encoder.net.layers, (16, 16))
    for net in (students.q, students.g, students.xi):
        rlkit_layers(net.layers, (32,))
    ensemble = PredictionEnsemble(4, 2, "reward", EnsembleConfig(members=3, hidden=(8,), init="rlkit"))
    rlkit_layers(ensemble.net.layers, (8,))
    plain = Students(4, 2, 1.0, DistillConfig(latent_dim=3, encoder_hidden=(16,), q_hidden=(32,),
                                               g_hidden=(32,), xi_hidden=(32,)))
    assert not torch.all(plain.q.layers[0].bias == 0.1)
