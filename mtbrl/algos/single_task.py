"""Appendix G: one training task's BCQ teacher evaluated on the test tasks, without task
inference, to show how much a distribution needs task inference at all."""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from mtbrl.algos.bcq import BCQ
from mtbrl.nets import Gaussian


class SingleTaskPolicy(nn.Module):
    """A ContextPolicy that ignores the context: z is unused, the teacher acts."""

    def __init__(self, bcq: BCQ):
        super().__init__()
        self.bcq = bcq

    def infer(self, context: torch.Tensor) -> Gaussian:
        return Gaussian(torch.zeros(1), torch.ones(1))

    def act(self, obs: np.ndarray, z: torch.Tensor) -> np.ndarray:
        return self.bcq.act(obs)


class SingleTaskBCQ:
    """Nothing to train: the stage-2 loop only evaluates it (`trains` is False)."""

    trains = False

    def __init__(self, bcq: BCQ):
        self.bcq, self.steps = bcq, 0

    @property
    def model(self) -> nn.Module:
        return nn.ModuleList([self.bcq.actor, self.bcq.critic, self.bcq.vae])

    def policy(self) -> SingleTaskPolicy:
        return SingleTaskPolicy(copy.deepcopy(self.bcq))

    def train_step(self) -> dict[str, float]:
        return {}

    def state_dict(self) -> dict:
        return {"steps": 0}

    def load_state_dict(self, state: dict) -> None:
        self.steps = int(state["steps"])
