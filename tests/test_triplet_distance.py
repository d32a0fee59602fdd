"""`distill.triplet_distance`: d(p, q) of Eq. 13 and of the hardest-pair mining, the KL (the
paper's) or half the squared distance between the posterior means (not the paper's); and, for
both of the triplet term's settings (this and `distill.triplet_form`), that the key reaches the
term and that an unknown key is one error naming it."""

from __future__ import annotations

import dataclasses
import math
from typing import get_args

import pytest
import torch

from test_standardise import full_model

from mtbrl.algos.distill import MBMLDistill
from mtbrl.algos.triplet import (DISTANCES, FORMS, hardest_pair_triplet, mean_distance,
                                 relabelled_triplet)
from mtbrl.config import ConfigError, TripletDistance, load_preset
from mtbrl.nets import Gaussian, kl_divergence


def one_pair(var: float, distance):
    """K=2, local task 0, Nc=3: anchor at 0, positive at 3, negative at 0.5, 2 anchor transitions."""
    own = Gaussian(torch.tensor([[[3.0]] * 3, [[0.5]] * 3]), torch.full((2, 3, 1), var))
    rel = Gaussian(torch.zeros(1, 2, 3, 1), torch.full((1, 2, 3, 1), var))
    anchors = torch.tensor([[[False, False, False], [True, True, False]]])
    ranks = torch.tensor([[[0, 1, 2], [0, 1, 2]]])
    return relabelled_triplet(own, rel, anchors, ranks, torch.tensor([0]), 2.0, distance).item()


def test_the_mean_distance_ignores_the_variances_where_the_kl_grows_as_their_inverse():
    expected = 0.5 * 9 - 0.5 * 0.25 + 2.0
    assert one_pair(0.5, mean_distance) == pytest.approx(expected)
    assert one_pair(0.02, mean_distance) == pytest.approx(expected)
    # the KL of the same sets: (mu diff)^2 / (2 var / 2 transitions), 25 times larger at var / 25
    kl_wide, kl_sharp = one_pair(0.5, kl_divergence), one_pair(0.02, kl_divergence)
    assert kl_wide == pytest.approx(9 / 0.5 - 0.25 / 0.5 + 2.0)
    assert kl_sharp - 2.0 == pytest.approx(25 * (kl_wide - 2.0))
    p, q = Gaussian(torch.tensor([1.0, -2.0]), torch.tensor([0.1, 4.0])), Gaussian(
        torch.zeros(2), torch.ones(2))
    assert mean_distance(p, q).item() == pytest.approx(2.5)
    assert mean_distance(p, q).item() == pytest.approx(kl_divergence(Gaussian(p.mean, q.var), q).item())


def test_the_hardest_pair_mining_uses_the_distance_too():
    # task 0's sets at 0 (sharp) and 1; task 1's at 2.5 (wide)
    post = Gaussian(torch.tensor([[[0.0], [1.0]], [[2.5], [2.5]]]),
                    torch.tensor([[[0.01], [1.0]], [[4.0], [4.0]]]))
    loss = hardest_pair_triplet(post, torch.tensor([0]), 3.0, mean_distance)
    assert loss[0, 0].item() == pytest.approx(0.5 * 1 - 0.5 * 6.25 + 3.0)
    assert loss[0, 1].item() == pytest.approx(0.5 * 1 - 0.5 * 2.25 + 3.0)
    kl = lambda m, v, m2, v2: 0.5 * (v / v2 + (m - m2) ** 2 / v2 - 1 - math.log(v / v2))  # noqa: E731
    expected_kl = kl(0.0, 0.01, 1.0, 1.0) - kl(0.0, 0.01, 2.5, 4.0) + 1.0  # 2.31 - 3.28 + 1
    kl_loss = hardest_pair_triplet(post, torch.tensor([0]), 1.0)[0, 0].item()
    assert kl_loss == pytest.approx(expected_kl, abs=1e-6)


def test_every_setting_has_a_distance():
    assert set(DISTANCES) == set(get_args(TripletDistance))
    assert DISTANCES["kl"] is kl_divergence


# (config key, its registry, the paper's key, the alternative, a key that is neither)
SETTINGS = [("triplet_distance", DISTANCES, "kl", "mean", "euclid"),
            ("triplet_form", FORMS, "hinge", "pull", "push")]


@pytest.mark.parametrize("variant", ["full", "no_relabelling"])
@pytest.mark.parametrize("key, registry, paper, other, _", SETTINGS)
def test_the_setting_reaches_the_triplet_term(key, registry, paper, other, _, variant, monkeypatch):
    calls, original = [], registry[other]

    def recording(*args):
        calls.append(len(args))
        return original(*args)

    monkeypatch.setitem(registry, other, recording)
    losses = {}
    for value in (paper, other):
        base = full_model(standardise=False)
        cfg = dataclasses.replace(base.cfg, **{key: value}, nr_contexts=3)
        algo = MBMLDistill(base.students, base.teachers, base.batches, cfg, variant, seed=0,
                           relabeller=base.relabeller)
        losses[value] = algo.train_step()["triplet_loss"]
        assert bool(calls) == (value == other)
    # the distance is called for d(a, p) and d(a, n) of the relabelled sets, once on the mined grid
    twice = variant == "full" and key == "triplet_distance"
    assert len(calls) == (2 if twice else 1)
    assert losses[paper] != pytest.approx(losses[other])


@pytest.mark.parametrize("key, registry, paper, other, unknown", SETTINGS)
def test_an_unknown_key_is_one_error_naming_it(key, registry, paper, other, unknown):
    cfg = load_preset("tiny", "HalfCheetahVel")
    assert getattr(cfg.distill, key) == paper
    assert getattr(cfg.replace({f"distill.{key}": other}).distill, key) == other
    with pytest.raises(ConfigError, match=key) as info:
        cfg.replace({f"distill.{key}": unknown}, where="sweep.yaml")
    assert paper in str(info.value) and "\n" not in str(info.value)
