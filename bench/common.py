"""Shared helpers of the benchmark scripts: timing medians, a device's matmul peak, and the
workspace set-up and teacher targets of the stage-2 diagnostics."""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch


def synchronize(device: torch.device | str = "cpu") -> None:
    """Wait for the device's queued work (CUDA runs asynchronously; the CPU needs nothing)."""
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize(device)


def median_time(fn: Callable[[], object], runs: int = 5, warmup: int = 1,
                device: torch.device | str = "cpu") -> float:
    """Median wall seconds of `runs` calls of fn after `warmup` calls (each call waited for on
    `device`)."""
    for _ in range(warmup):
        fn()
    synchronize(device)
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        synchronize(device)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def matmul_peak_gflops(threads: int, dtype=torch.float32, n: int | None = None, reps: int = 10,
                       device: torch.device | str = "cpu") -> float:
    """Achieved GFLOP/s of a large square matmul with `threads` CPU threads or on a GPU (the
    practical peak; on CUDA fp32 runs as TF32 when torch allows it, as mtbrl's device does)."""
    device = torch.device(device)
    n = n or (8192 if device.type == "cuda" else 2048)
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        a = torch.randn(n, n, dtype=dtype, device=device)
        b = torch.randn(n, n, dtype=dtype, device=device)

        def run():
            for _ in range(reps):
                a @ b

        seconds = median_time(run, runs=5, warmup=1, device=device)
        return 2 * n**3 * reps / seconds / 1e9
    finally:
        torch.set_num_threads(previous)


def count_flops(fn: Callable[[], object]) -> int:
    """FLOPs of one call of fn (forward, backward and optimiser matmuls), by torch's counter."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops()


def task_range(text: str) -> list[int]:
    """'0-4' -> [0, 1, 2, 3, 4]; '0,3,8' -> [0, 3, 8]."""
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += range(int(lo), int(hi or lo) + 1)
    return out


def workspace_parser(doc: str) -> argparse.ArgumentParser:
    """The arguments every script reading a workspace's stages 0-1 takes: --root, --preset,
    --distribution, --data-seed and --set (the data and teachers' settings as they were made)."""
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", required=True)
    p.add_argument("--preset", default="quickstart")
    p.add_argument("--distribution", default="HalfCheetahVel")
    p.add_argument("--data-seed", type=int, default=0)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    return p


def workspace_algorithm(root: str, preset: str, distribution: str, overrides: list[str],
                        method: str | None = None, address: str | None = None):
    """(cfg, teacher keys, stage-2 algorithm over every training task) of a workspace whose
    stages 0-1 are made if missing; `overrides` are `--set KEY=VALUE` strings."""
    from mtbrl.cli import apply_sets
    from mtbrl.config import load_preset
    from mtbrl.pipeline.stage2 import build_algorithm
    from mtbrl.pipeline.stages import ensure_stages

    top = {"method": method} if method else {}
    cfg = apply_sets(load_preset(preset, distribution, **top), overrides)
    stages = ensure_stages(cfg, root, address=address, show=False)
    keys = [s["keys"] for s in stages.teachers]
    return cfg, keys, build_algorithm(cfg, root, stages.data_dir, keys, list(range(len(keys))))


def decoder_targets(teachers, streams, k: int, n: int):
    """The distillation's own draws (Alg. 4): n states of each of k tasks, nu from each task's
    stream, and the teachers' decoder outputs G_i(s, nu) that G_D regresses on (Eq. 15)."""
    batch = streams.sample(n)
    obs, act = batch.obs.reshape(k, n, -1), batch.action.reshape(k, n, -1)
    nu = streams.draw(lambda g: torch.randn(n, teachers.latent_dim, generator=g)).clamp(-0.5, 0.5)
    with torch.no_grad():
        _, a_hat, _ = teachers.targets(obs, act, nu)
    return obs, nu, a_hat
