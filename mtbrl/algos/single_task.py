"""Appendix G: one training task's BCQ teacher evaluated on the test tasks, without task
inference, to show how much a distribution needs task inference at all."""

from __future__ import annotations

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
        self.networks = nn.ModuleList([bcq.actor, bcq.critic, bcq.vae])  # moved with the policy

    def infer(self, context: torch.Tensor) -> Gaussian:
        device = self.bcq.device
        return Gaussian(torch.zeros(1, device=device), torch.ones(1, device=device))

    def act(self, obs: np.ndarray, z: torch.Tensor) -> np.ndarray:
        return self.bcq.act(obs)


class SingleTaskBCQ:
    """Nothing to train: the stage-2 loop only evaluates it (`trains` is False)."""

    trains = False

    def __init__(self, bcq: BCQ):
        self.bcq, self.steps = bcq, 0

    @property
    def device(self) -> torch.device:
        return self.bcq.device

    @property
    def model(self) -> nn.Module:
        return nn.ModuleList([self.bcq.actor, self.bcq.critic, self.bcq.vae])

    def policy(self, device: torch.device | str = "cpu") -> SingleTaskPolicy:
        return SingleTaskPolicy(self.bcq.acting_copy(device))

    def train_step(self) -> dict[str, float]:
        return {}

    def state_dict(self) -> dict:
        return {"steps": 0}

    def load_state_dict(self, state: dict) -> None:
        self.steps = int(state["steps"])
