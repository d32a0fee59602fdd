"""The contract of every stage-2 method, and the data-parallel arithmetic they share.

`Stage2Method` is what the stage-2 loop (pipeline/train_job.py) and the registry that builds
the methods (pipeline/stage2.py) rely on; `Stage2Base` holds what the trained methods have in
common (their tasks, device, per-task random streams, step counter and checkpoint state), and
`DataParallel` says which tasks a worker owns and how its gradients meet the other workers'.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol, runtime_checkable

import torch
from torch import nn

from mtbrl.algos.policy import ContextPolicy
from mtbrl.data import MultiTaskBatch, TaskStreams
from mtbrl.nets import ContextEncoder, Standardiser, fit_if_standardiser


class InputStatistics(NamedTuple):
    """What a method's input standardisers are fitted to (`Stage2Base.input_statistics`)."""

    obs_mean: torch.Tensor
    obs_std: torch.Tensor
    context_mean: torch.Tensor
    context_std: torch.Tensor


@runtime_checkable
class Stage2Method(Protocol):
    """One stage-2 method: trained by `train_step`, evaluated through `policy()` (Alg. 5)."""

    trains: bool  # False: nothing to train, the loop only evaluates (appendix G)
    steps: int
    device: torch.device

    @property
    def model(self) -> nn.Module:
        """The trainable networks: what data parallelism keeps identical across workers."""
        ...

    def train_step(self) -> dict[str, float]: ...

    def policy(self, device: torch.device | str = "cpu") -> ContextPolicy:
        """A copy of the policy (`infer`, `act`) on `device`: Alg. 5 runs in CPU Ray tasks."""
        ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


def _identity(t: torch.Tensor) -> torch.Tensor:
    return t


@dataclass
class DataParallel:
    """The tasks this worker owns, and the collectives that join it to the others
    (pipeline/distributed.py: `gather` all-gathers a (K_local, ...) tensor into (K, ...) in
    rank order, `grad_sync` averages gradients in place: the mean over workers, as DDP).

    The arithmetic: a worker's loss is its share of the global loss (its tasks' terms, normalised
    by the global K where the global loss is a mean), so the global gradient is the SUM of the
    workers' gradients. `grad_sync` divides that sum by the world size; every backward therefore
    scales its loss by `world_size` first (`sum_scale`). A loss that is a mean over the local
    tasks' samples is turned into that share by K_local / K first (`mean_scale` does both).
    """

    local: list[int]
    n_tasks: int
    world_size: int = 1
    gather: Callable[[torch.Tensor], torch.Tensor] = field(default=_identity)
    grad_sync: Callable[[list[torch.Tensor | None]], None] | None = None

    @classmethod
    def single(cls, n_tasks: int) -> "DataParallel":
        """One worker owning all `n_tasks` tasks."""
        return cls(list(range(n_tasks)), n_tasks)

    @property
    def sum_scale(self) -> int:
        """For a loss that is this worker's share of the global loss."""
        return self.world_size

    @property
    def mean_scale(self) -> float:
        """For a loss that is a mean over this worker's tasks' samples (the global loss being the
        mean over all K tasks')."""
        return len(self.local) * self.world_size / self.n_tasks

    def sync(self, params: Iterable[nn.Parameter]) -> None:
        """Average the gradients of `params` over the workers (nothing with one worker)."""
        if self.grad_sync is not None:
            self.grad_sync([p.grad for p in params])

    def backward(self, loss: torch.Tensor, params: Iterable[nn.Parameter], scale: float,
                 retain_graph: bool = False) -> None:
        """(loss * scale).backward(), then the gradients of `params` averaged over workers
        (`retain_graph`: a later backward goes through part of the same graph)."""
        (loss * scale).backward(retain_graph=retain_graph)
        self.sync(params)


class Stage2Base:
    """What the trained stage-2 methods share: their tasks (`parallel`), the device, one random
    stream per task, a step counter and the checkpoint state built from `_stateful()`."""

    trains = True

    def __init__(self, batches: MultiTaskBatch, parallel: DataParallel | None, seed: int,
                 device: torch.device | str):
        self.device = torch.device(device)
        self.parallel = parallel or DataParallel.single(len(batches))
        self.local = list(self.parallel.local)
        if len(batches) != len(self.local):
            raise ValueError(f"{len(batches)} task batches for {len(self.local)} local tasks")
        self.batches = batches.to(self.device)
        self.streams = TaskStreams(self.batches, self.local, seed)
        self.steps = 0

    def _step(self, loss: torch.Tensor, opts: list[torch.optim.Optimizer], modules,
              scale: float = 1.0, zero: list[torch.optim.Optimizer] | None = None,
              retain_graph: bool = False) -> None:
        """Backward `loss * scale` into `modules`' gradients (averaged over workers), then step
        `opts`; `zero` (default `opts`): the optimisers whose gradients are cleared first."""
        for opt in opts if zero is None else zero:
            opt.zero_grad(set_to_none=True)
        self.parallel.backward(loss, [p for m in modules for p in m.parameters()], scale,
                               retain_graph)
        for opt in opts:
            opt.step()

    def input_statistics(self) -> "InputStatistics":
        """Mean and std over all K tasks' batches (each task weighing the same), of the
        observations and of the context transitions (s, a, r, s') with the actions left as they
        are: every worker computes its tasks' moments and `gather` joins them, so any split of
        the tasks over workers gets the same numbers."""
        contexts = [b.take(torch.arange(len(b))).context() for b in self.batches.batches]
        moments = torch.stack([torch.stack([c.mean(0), c.square().mean(0)]) for c in contexts])
        moments = self.parallel.gather(moments.to(self.device)).mean(0)
        mean, std = moments[0], (moments[1] - moments[0].square()).clamp_min(0).sqrt()
        d_obs, d_act = self.batches.obs_dim, self.batches.act_dim
        actions = slice(d_obs, d_obs + d_act)
        mean[actions], std[actions] = 0.0, 1.0
        return InputStatistics(mean[:d_obs], std[:d_obs], mean, std)

    def fit_standardisers(self, encoder: ContextEncoder, obs_inputs: nn.Module) -> None:
        """Fit the encoder's and the states' standardisers (those that are Standardisers, i.e.
        where the method's config says `standardise`) to `input_statistics`; nothing, and no
        collective, where neither is."""
        if not any(isinstance(m, Standardiser) for m in (encoder.inputs, obs_inputs)):
            return
        stats = self.input_statistics()
        fit_if_standardiser(obs_inputs, stats.obs_mean, stats.obs_std)
        fit_if_standardiser(encoder.inputs, stats.context_mean, stats.context_std)

    def _stateful(self) -> dict[str, Any]:
        """name -> every object with state_dict / load_state_dict that a checkpoint holds."""
        raise NotImplementedError

    def state_dict(self) -> dict:
        return {**{name: part.state_dict() for name, part in self._stateful().items()},
                "generators": self.streams.state_dict(), "steps": self.steps}

    def load_state_dict(self, state: dict) -> None:
        for name, part in self._stateful().items():
            if name not in state and not part.state_dict():
                continue  # a part without state (an identity standardiser) an older checkpoint lacks
            part.load_state_dict(state[name])
        self.streams.load_state_dict(state["generators"])
        self.steps = int(state["steps"])

