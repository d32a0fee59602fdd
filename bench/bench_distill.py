"""Stage 2 speed: one distillation step (teachers, encoder, relabelling, students, Adam) at the
quickstart and paper sizes, fp32 and bf16 autocast, on one or more devices, side by side in one
run (docs/benchmarks.md).

Prints steps/s, GFLOP per step (torch.utils.flop_counter over the whole step), achieved GFLOP/s
and its fraction of the device's matmul peak measured here (fp32 rows against the fp32 peak,
TF32 on CUDA; bf16 rows against the bf16 peak), median of >= 5 steps after warm-up; the
projected stage-2 training time of one paper-preset HalfCheetahVel run at that rate; then the
mean loss over steps 200-300 of bf16 against fp32 from the same seed. `--compile STEPS` also
times the quickstart step with `distill.compile` (torch.compile of its networks), interleaved
with the eager step for STEPS steps, and prints the compile time.

    python bench/bench_distill.py                       # the CPU
    python bench/bench_distill.py --device cpu cuda     # the CPU and the GPU, side by side
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import count_flops, matmul_peak_gflops, median_time, synchronize  # noqa: E402

from mtbrl.algos.bcq import BCQ  # noqa: E402
from mtbrl.algos.distill import MBMLDistill, TeacherStack  # noqa: E402
from mtbrl.algos.ensembles import PredictionEnsemble, Relabeller  # noqa: E402
from mtbrl.algos.policy import Students  # noqa: E402
from mtbrl.config import load_preset  # noqa: E402
from mtbrl.data import MultiTaskBatch, TaskBatch  # noqa: E402
from mtbrl.nets import resolve_device  # noqa: E402
from mtbrl.pipeline.runtime import keep_freed_memory  # noqa: E402

OBS, ACT, K, N = 20, 6, 10, 5_000  # HalfCheetahVel, 10 training tasks, random transitions
TABLE_10_HOURS = 26.6  # the full model on HalfCheetahVel, 2 GPUs + 8 CPUs, stages 0-2 and evaluation


def build(preset: str, precision: str, device: torch.device, seed: int = 0,
          compiled: bool = False) -> MBMLDistill:
    cfg = load_preset(preset, "HalfCheetahVel").replace({"distill.precision": precision,
                                                          "distill.reward_threshold": 1e9,
                                                          "distill.compile": compiled})
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    batches = MultiTaskBatch([TaskBatch(rng.normal(size=(N, OBS)), rng.uniform(-1, 1, (N, ACT)),
                                        rng.normal(size=N), rng.normal(size=(N, OBS)), np.zeros(N))
                              for _ in range(K)], device)
    teachers = TeacherStack([BCQ(OBS, ACT, 1.0, cfg.teachers.bcq, device=device) for _ in range(K)])
    relabeller = Relabeller([PredictionEnsemble(OBS, ACT, "reward", cfg.teachers.reward_ensemble,
                                                device) for _ in range(K)])
    students = Students(OBS, ACT, 1.0, cfg.distill, device=device)
    return MBMLDistill(students, teachers, batches, cfg.distill, "full", seed, relabeller=relabeller)


def bench(preset: str, precision: str, device: torch.device, runs: int) -> dict:
    algo = build(preset, precision, device)
    algo.train_step()  # warm-up before counting (lazy CUDA initialisation, allocator)
    flops = count_flops(algo.train_step)
    seconds = median_time(algo.train_step, runs=runs, warmup=2, device=device)
    return {"steps_s": 1 / seconds, "gflop": flops / 1e9, "gflops": flops / seconds / 1e9}


def compare_compiled(preset: str, device: torch.device, steps: int) -> tuple[float, float, float]:
    """(eager steps/s, compiled steps/s, seconds to compile) with the two steps interleaved, so
    both see the same load on a shared machine."""
    eager, compiled = build(preset, "fp32", device), build(preset, "fp32", device, compiled=True)
    start = time.perf_counter()
    for _ in range(3):
        compiled.train_step()
    synchronize(device)
    compile_s = time.perf_counter() - start
    eager.train_step()
    a, b = [], []
    for _ in range(steps):
        for algo, times in ((eager, a), (compiled, b)):
            start = time.perf_counter()
            algo.train_step()
            synchronize(device)
            times.append(time.perf_counter() - start)
    return 1 / statistics.median(a), 1 / statistics.median(b), compile_s


def loss_curve(preset: str, precision: str, device: torch.device, steps: int) -> list[float]:
    algo = build(preset, precision, device)
    return [algo.train_step()["loss"] for _ in range(steps)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", nargs="+", default=["cpu"], help="cpu, cuda, cuda:N, auto")
    parser.add_argument("--threads", type=int, default=2, help="CPU threads")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--presets", nargs="+", default=["quickstart", "paper"])
    parser.add_argument("--loss-steps", type=int, default=300, help="0 skips the bf16 loss check")
    parser.add_argument("--loss-preset", default="paper")
    parser.add_argument("--compile", type=int, default=0, metavar="STEPS",
                        help="also time the torch.compile'd quickstart step (STEPS interleaved)")
    args = parser.parse_args()
    keep_freed_memory()
    torch.set_num_threads(args.threads)
    paper = load_preset("paper", "HalfCheetahVel").stage2
    paper_steps = paper.epochs * paper.steps_per_epoch
    print(f"torch {torch.__version__}, {args.threads} CPU threads")
    for spec in args.device:
        device = resolve_device(spec)
        name = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU"
        peak32 = matmul_peak_gflops(args.threads, torch.float32, device=device)
        peak16 = matmul_peak_gflops(args.threads, torch.bfloat16, device=device)
        fp32 = "TF32" if device.type == "cuda" else "fp32"
        print(f"[{device} {name}] matmul peak {fp32} {peak32:.0f} GFLOP/s, bf16 {peak16:.0f} GFLOP/s")
        for preset in args.presets:
            rates = {}
            for precision in ("fp32", "bf16"):
                r = bench(preset, precision, device, args.runs)
                rates[precision] = r["steps_s"]
                peak, label = (peak32, fp32) if precision == "fp32" else (peak16, "bf16")
                print(f"[{device}] {preset:>10} {precision}: {r['steps_s']:.3f} steps/s, "
                      f"{r['gflop']:.1f} GFLOP/step, {r['gflops']:.0f} GFLOP/s = "
                      f"{100 * r['gflops'] / peak:.0f}% of the {label} peak")
                if preset == "paper":
                    hours = paper_steps / r["steps_s"] / 3600
                    print(f"[{device}] {'':>10} {precision}: {paper_steps} steps of one paper-preset "
                          f"HalfCheetahVel run = {hours:.1f} h of training (Table 10: "
                          f"{TABLE_10_HOURS} h for the whole experiment)")
            print(f"[{device}] {preset:>10} bf16 / fp32 step rate: {rates['bf16'] / rates['fp32']:.2f}x")
        if args.compile:
            eager, compiled, seconds = compare_compiled("quickstart", device, args.compile)
            print(f"[{device}] quickstart fp32, torch.compile'd networks: {compiled:.2f} vs eager "
                  f"{eager:.2f} steps/s = {compiled / eager:.2f}x (compiling: {seconds:.0f} s)")
        if args.loss_steps:
            lo = max(0, args.loss_steps - 100)
            a = np.mean(loss_curve(args.loss_preset, "fp32", device, args.loss_steps)[lo:])
            b = np.mean(loss_curve(args.loss_preset, "bf16", device, args.loss_steps)[lo:])
            print(f"[{device}] {args.loss_preset} mean loss over steps {lo}-{args.loss_steps}: "
                  f"{fp32} {a:.4f}, bf16 {b:.4f} ({100 * abs(b - a) / abs(a):.1f}% apart)")


if __name__ == "__main__":
    main()
