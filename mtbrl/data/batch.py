"""In-memory task batches with fast uniform sampling of transitions and context sets."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from mtbrl.data.io import read_task_batch


class Transitions(NamedTuple):
    """A mini-batch (..., n, d): reward and terminal keep a trailing dim of 1."""

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    terminal: torch.Tensor

    def context(self) -> torch.Tensor:
        """(s, a, r, s') concatenated: the input of the task inference module."""
        return torch.cat([self.obs, self.action, self.reward, self.next_obs], dim=-1)

    def to(self, device: torch.device | str) -> "Transitions":
        return Transitions(*(t.to(device) for t in self))


class TaskBatch:
    """One task's fixed batch B_i as torch tensors (float32), sampled with a torch.Generator."""

    def __init__(self, obs: np.ndarray, action: np.ndarray, reward: np.ndarray,
                 next_obs: np.ndarray, terminal: np.ndarray, metadata: dict | None = None):
        self.obs = torch.from_numpy(np.array(obs, np.float32))
        self.action = torch.from_numpy(np.array(action, np.float32))
        self.reward = torch.from_numpy(np.array(reward, np.float32)).reshape(-1, 1)
        self.next_obs = torch.from_numpy(np.array(next_obs, np.float32))
        self.terminal = torch.from_numpy(np.array(terminal, np.float32)).reshape(-1, 1)
        self.metadata = metadata or {}

    @classmethod
    def from_arrays(cls, arrays: dict, metadata: dict | None = None) -> "TaskBatch":
        return cls(arrays["obs"], arrays["action"], arrays["reward"], arrays["next_obs"],
                   arrays["terminal"], metadata)

    @classmethod
    def load(cls, path: str | Path, distribution: str | None = None) -> "TaskBatch":
        arrays, meta = read_task_batch(path, distribution)
        return cls.from_arrays(arrays, meta)

    def __len__(self) -> int:
        return self.obs.shape[0]

    @property
    def obs_dim(self) -> int:
        return self.obs.shape[1]

    @property
    def act_dim(self) -> int:
        return self.action.shape[1]

    @property
    def transition_dim(self) -> int:
        return 2 * self.obs_dim + self.act_dim + 1

    @property
    def fingerprint(self) -> str:
        return self.metadata.get("content_sha256", "")

    def take(self, index: torch.Tensor) -> Transitions:
        return Transitions(self.obs[index], self.action[index], self.reward[index],
                           self.next_obs[index], self.terminal[index])

    def sample(self, n: int, generator: torch.Generator | None = None) -> Transitions:
        """n transitions drawn uniformly with replacement."""
        return self.take(torch.randint(len(self), (n,), generator=generator))

    def sample_context(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """A context set of n transitions, (n, transition_dim)."""
        return self.sample(n, generator).context()


class MultiTaskBatch:
    """K task batches in one concatenated store on `device`: sampling all tasks at once is one
    gather there. Indices are drawn on the CPU (the generators' device) and moved once."""

    def __init__(self, batches: Sequence[TaskBatch], device: torch.device | str = "cpu"):
        if not batches:
            raise ValueError("MultiTaskBatch needs at least one task batch")
        self.batches = list(batches)
        self.device = torch.device(device)
        self.store = Transitions(*(torch.cat([getattr(b, f) for b in batches]).to(self.device)
                                   for f in Transitions._fields))
        sizes = torch.tensor([len(b) for b in batches], device="cpu")
        self.sizes = sizes
        self.offsets = torch.cumsum(sizes, 0) - sizes

    def to(self, device: torch.device | str) -> "MultiTaskBatch":
        """The same tasks with the store on `device` (itself if it is there already)."""
        return self if torch.device(device) == self.device else MultiTaskBatch(self.batches, device)

    def __len__(self) -> int:
        return len(self.batches)

    @property
    def obs_dim(self) -> int:
        return self.batches[0].obs_dim

    @property
    def act_dim(self) -> int:
        return self.batches[0].act_dim

    @property
    def transition_dim(self) -> int:
        return self.batches[0].transition_dim

    def sample(self, n: int, generator: torch.Generator | None = None,
               tasks: torch.Tensor | None = None) -> Transitions:
        """(K, n, d) tensors: n uniform transitions from each task (or from `tasks` only)."""
        return self.take(self.indices(n, generator, tasks))

    def indices(self, n: int, generator: torch.Generator | None = None,
                tasks: torch.Tensor | None = None) -> torch.Tensor:
        """(K, n) rows of the store, drawn on the CPU."""
        tasks = torch.arange(len(self), device="cpu") if tasks is None else tasks
        u = torch.rand(len(tasks), n, generator=generator, device="cpu")
        return self.offsets[tasks, None] + (u * self.sizes[tasks, None]).long()

    def take(self, index: torch.Tensor) -> Transitions:
        index = index.to(self.device)
        return Transitions(*(t[index] for t in self.store))


class TaskStreams:
    """The random streams of some tasks of a MultiTaskBatch: every draw for task i comes from
    task i's own generator (seeded by (seed, i)), so any split of the tasks over data-parallel
    workers draws the same numbers for each task. The generators live on the CPU (so any
    device draws the same numbers too); what they draw is moved to the batches' device."""

    def __init__(self, batches: MultiTaskBatch, tasks: Sequence[int], seed: int):
        self.batches, self.tasks = batches, list(tasks)
        self.device = batches.device
        self.generators = [torch.Generator("cpu").manual_seed(seed * 100_003 + i) for i in self.tasks]

    def sample(self, n: int) -> Transitions:
        """(K_local, n, .): n transitions of each task, from its own stream (one gather)."""
        index = torch.cat([self.batches.indices(n, g, tasks=torch.tensor([local], device="cpu"))
                           for local, g in enumerate(self.generators)])
        return self.batches.take(index)

    def draw(self, fn) -> torch.Tensor:
        """fn(generator) for every task, drawn on the CPU, stacked and moved: (K_local, ...)."""
        with torch.device("cpu"):
            return torch.stack([fn(g) for g in self.generators]).to(self.device)

    def state_dict(self) -> dict:
        return {i: g.get_state() for i, g in zip(self.tasks, self.generators)}

    def load_state_dict(self, states: dict) -> None:
        for i, g in zip(self.tasks, self.generators):
            g.set_state(states[i])
