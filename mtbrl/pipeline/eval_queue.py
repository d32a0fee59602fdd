"""Stage 2's evaluations, run while the next epochs train.

The evaluation after epoch e (Alg. 5 on a copy of the policy as it was then) runs as Ray tasks
in the CPUs reserved for child tasks (a Tune trial's evaluation bundle) while epochs e+1, ...
train in the worker. The rows of epoch e, and of every epoch after it, wait until it returns,
so the results table receives the epochs in order and with the values that waiting for it
would have given: the copy and the evaluation seeds fix them. At most one evaluation runs at
a time (the next one waits for it, and the last epoch evaluates after it and waits).

A checkpoint holds the running evaluation's policy copy and the rows that wait for it
(`state_dict`); a run resumed from it starts that evaluation again (`load_state_dict`) and
writes the same rows. Without reserved CPUs (children cpus None: a Train job evaluates in
rank 0 itself, and so does an in-process sweep trial of `children_per_trial: 0`), or with
children["overlap"] False, every evaluation is waited for at once, in this process.
"""

from __future__ import annotations

from collections.abc import Callable

from mtbrl.config import ExperimentConfig
from mtbrl.pipeline.stage2 import Evaluation, evaluation_protocol, evaluation_tasks, start_evaluation

# emit(epoch, progress, metrics, evaluations or None): one epoch's rows, in epoch order
Emit = Callable[[int, dict, dict, list | None], None]
Clock = Callable[[], float]


def evaluation_seed(cfg: ExperimentConfig, epoch: int) -> int:
    return cfg.seed * 7919 + epoch


class EvaluationQueue:
    """`emit` receives each epoch's progress with "wall_s" set to `clock()` when its rows are
    complete (its evaluation included), as they were when every evaluation was waited for."""

    def __init__(self, cfg: ExperimentConfig, epochs: int, children: dict, emit: Emit,
                 clock: Clock):
        self.cfg, self.epochs, self._emit, self.clock = cfg, epochs, emit, clock
        self.where = {"cpus": children.get("cpus", 1),
                      "placement_group": children.get("placement_group")}
        self.overlap = children.get("overlap", True) and self.where["cpus"] is not None
        self.pending: tuple[int, object, Evaluation] | None = None  # epoch, policy copy, running
        self.held: list[tuple[int, dict, dict]] = []  # (epoch, progress, metrics) waiting for it

    def end_epoch(self, epoch: int, progress: dict, metrics: dict,
                  policy: Callable[[], object]) -> tuple[int, float] | None:
        """Epoch `epoch` has trained: emit the rows that are due and start its evaluation
        where the protocol has one (`policy()`: a copy of the policy now). Returns the epoch
        and mean test return of the (latest) evaluation that finished in this call, or None."""
        protocol = evaluation_protocol(self.cfg, epoch, self.epochs)
        last = epoch == self.epochs - 1
        finished = None
        if self.pending is not None and (protocol is not None or last or self.pending[2].ready()):
            finished = self._finish()
        if protocol is None:
            if self.pending is not None:
                self.held.append((epoch, progress, metrics))
            else:
                self.emit(epoch, progress, metrics, None)
            return finished
        snapshot = policy()
        self.pending = (epoch, snapshot, self._start(epoch, snapshot))
        self.held = [(epoch, progress, metrics)]
        return finished if self.overlap and not last else self._finish()

    def state_dict(self) -> dict:
        """The running evaluation (its epoch and policy copy) and the rows waiting for it."""
        if self.pending is None:
            return {}
        epoch, snapshot, _ = self.pending
        return {"epoch": epoch, "policy": snapshot, "held": list(self.held)}

    def load_state_dict(self, state: dict | None) -> None:
        """Start again the evaluation a checkpoint was waiting for (nothing if none)."""
        if state:
            epoch = int(state["epoch"])
            self.pending = (epoch, state["policy"], self._start(epoch, state["policy"]))
            self.held = [(int(e), dict(p), dict(m)) for e, p, m in state["held"]]

    def emit(self, epoch: int, progress: dict, metrics: dict, evaluations: list | None) -> None:
        self._emit(epoch, {**progress, "wall_s": self.clock()}, metrics, evaluations)

    def _start(self, epoch: int, snapshot) -> Evaluation:
        protocol = evaluation_protocol(self.cfg, epoch, self.epochs)
        return start_evaluation(snapshot, self.cfg, seed=evaluation_seed(self.cfg, epoch),
                                protocol=protocol, **self.where)

    def _finish(self) -> tuple[int, float]:
        """Wait for the running evaluation; emit its epoch's rows and those held after it."""
        epoch, _, running = self.pending
        returns = running.result()
        tasks = evaluation_tasks(self.cfg, evaluation_protocol(self.cfg, epoch, self.epochs))
        evaluations = list(zip(range(len(returns)), tasks, returns))
        (first, progress, metrics), *later = self.held
        self.emit(first, progress, metrics, evaluations)
        for held in later:
            self.emit(*held, None)
        self.pending, self.held = None, []
        return epoch, sum(e.reported_return for e in returns) / len(returns)
