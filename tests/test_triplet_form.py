"""`distill.triplet_form`: Eq. 13's hinge (the paper's) or its anchor-positive term alone
("pull", not the paper's), on the relabelled sets and on the hardest-pair mining (the wiring and
the key's error: tests/test_triplet_distance.py, for both settings)."""

from __future__ import annotations

from typing import get_args

import pytest
import torch

from mtbrl.algos.triplet import (FORMS, hardest_pair_triplet, hinge, mean_distance, pull,
                                 relabelled_triplet)
from mtbrl.config import TripletForm
from mtbrl.nets import Gaussian


def pair_sets(anchor_at: float, positive_at: float, negative_at: float):
    """K=2, local task 0, Nc=3, unit variances: x_{1->0} of 2 transitions at `anchor_at`,
    task 0's context at `positive_at`, batch 1 as it is at `negative_at`."""
    own = Gaussian(torch.tensor([[[positive_at]] * 3, [[negative_at]] * 3]), torch.ones(2, 3, 1))
    rel_mean = torch.full((1, 2, 3, 1), anchor_at, requires_grad=True)
    rel = Gaussian(rel_mean, torch.ones(1, 2, 3, 1))
    anchors = torch.tensor([[[False, False, False], [True, True, False]]])
    ranks = torch.tensor([[[0, 1, 2], [0, 1, 2]]])
    return rel_mean, (own, rel, anchors, ranks, torch.tensor([0]), 2.0, mean_distance)


def test_the_pull_goes_on_where_the_hinge_is_met():
    # the anchor is 1 from the positive and 10 from the negative: the margin of 2 is met
    rel_mean, args = pair_sets(0.0, 1.0, 10.0)
    met = relabelled_triplet(*args, form=hinge)
    assert met.item() == 0.0
    met.sum().backward()
    assert rel_mean.grad.abs().sum().item() == 0.0
    rel_mean, args = pair_sets(0.0, 1.0, 10.0)
    pulled = relabelled_triplet(*args, form=pull)
    assert pulled.item() == pytest.approx(0.5)  # 0.5 (0 - 1)^2, no negative, no margin
    pulled.sum().backward()
    # d/dmu of 0.5 (mu - 1)^2 at the product of the two anchor factors (their mean): -1 each half
    assert rel_mean.grad[0, 1, :2, 0].tolist() == pytest.approx([-0.5, -0.5])
    assert rel_mean.grad[0, 1, 2, 0].item() == 0.0  # not an anchor
    # where the hinge is active the two differ by exactly -d(a, n) + m
    _, args = pair_sets(0.0, 3.0, 0.5)
    assert relabelled_triplet(*args).item() == pytest.approx(4.5 - 0.125 + 2.0)
    assert relabelled_triplet(*args, form=pull).item() == pytest.approx(4.5)


def test_the_hardest_pair_pull_is_the_hardest_positive_alone():
    # task 0's sets at 0 and 1, task 1's at 0.5 and 4: anchor 0's hardest positive is at 1
    post = Gaussian(torch.tensor([[[0.0], [1.0]], [[0.5], [4.0]]]), torch.ones(2, 2, 1))
    loss = hardest_pair_triplet(post, torch.tensor([0]), 3.0, mean_distance, pull)
    assert loss[0].tolist() == pytest.approx([0.5, 0.5])
    hinged = hardest_pair_triplet(post, torch.tensor([0]), 3.0, mean_distance)
    assert hinged[0].tolist() == pytest.approx([0.5 - 0.125 + 3.0, 0.5 - 0.125 + 3.0])


def test_every_setting_has_a_form():
    assert set(FORMS) == set(get_args(TripletForm))
    assert FORMS["hinge"] is hinge and FORMS["pull"] is pull
