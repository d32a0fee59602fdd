"""Progress over many Ray tasks: tasks push counters to a tiny actor, the driver draws one bar."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import ray
from tqdm.auto import tqdm


@ray.remote(num_cpus=0)
class ProgressBoard:
    """Holds the latest (done, info) of every task; read by the driver's progress bar."""

    def __init__(self):
        self.state: dict = {}

    def update(self, key, done: int, info: str = "") -> None:
        self.state[key] = (done, info)

    def read(self) -> dict:
        return dict(self.state)


class Reporter:
    """What a remote task holds: `reporter(done, info)` pushes at most every `interval` s."""

    def __init__(self, board, key, interval: float = 1.0):
        self.board, self.key, self.interval, self.last = board, key, interval, 0.0

    def __call__(self, done: int, info: str = "", force: bool = False) -> None:
        now = time.monotonic()
        if self.board is not None and (force or now - self.last >= self.interval):
            self.board.update.remote(self.key, done, info)
            self.last = now


def wait_with_progress(refs: Sequence, board, total: int, desc: str, unit: str,
                       on_result: Callable[[object, object], str | None],
                       keys: Sequence | None = None, show: bool = True) -> list:
    """Wait for `refs`; one bar of summed counters; `on_result(key, result)` may return a line."""
    keys = list(keys) if keys is not None else list(range(len(refs)))
    key_of = {ref: key for ref, key in zip(refs, keys)}
    results: dict = {}
    pending = list(refs)
    with tqdm(total=total, desc=desc, unit=unit, disable=not show, dynamic_ncols=True) as bar:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=1.0)
            for ref in ready:
                key = key_of[ref]
                results[key] = ray.get(ref)
                line = on_result(key, results[key])
                if line:
                    bar.write(line)
            if board is None:  # no counters: one step per finished ref
                bar.n = len(results)
                bar.refresh()
                continue
            state = ray.get(board.read.remote())
            bar.n = min(total, sum(done for done, _ in state.values()))
            infos = [info for _, info in state.values() if info]
            if infos:
                bar.set_postfix_str(" | ".join(infos[-3:]), refresh=False)
            bar.refresh()
    return [results[k] for k in keys]
