"""Shared helpers of the benchmark scripts: timing medians and this CPU's matmul peak."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import torch


def median_time(fn: Callable[[], object], runs: int = 5, warmup: int = 1) -> float:
    """Median wall seconds of `runs` calls of fn after `warmup` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def matmul_peak_gflops(threads: int, dtype=torch.float32, n: int = 2048, reps: int = 10) -> float:
    """Achieved GFLOP/s of a large square matmul with `threads` threads (the practical peak)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)

        def run():
            for _ in range(reps):
                a @ b

        seconds = median_time(run, runs=5, warmup=1)
        return 2 * n**3 * reps / seconds / 1e9
    finally:
        torch.set_num_threads(previous)


def count_flops(fn: Callable[[], object]) -> int:
    """FLOPs of one call of fn (forward, backward and optimiser matmuls), by torch's counter."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops()
