"""Stage 2 speed: one distillation step (teachers, encoder, relabelling, students, Adam) at the
quickstart and paper sizes, fp32 and bf16 autocast, side by side in one run (docs/benchmarks.md).

Prints steps/s, GFLOP per step (torch.utils.flop_counter over the whole step), achieved GFLOP/s
and its fraction of this CPU's matmul peak measured here, median of >= 5 steps after warm-up;
then the mean loss over steps 200-300 of bf16 against fp32 from the same seed.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import count_flops, matmul_peak_gflops, median_time  # noqa: E402

from mtbrl.algos.bcq import BCQ  # noqa: E402
from mtbrl.algos.distill import MBMLDistill, TeacherStack  # noqa: E402
from mtbrl.algos.ensembles import PredictionEnsemble, Relabeller  # noqa: E402
from mtbrl.algos.policy import Students  # noqa: E402
from mtbrl.config import load_preset  # noqa: E402
from mtbrl.data import MultiTaskBatch, TaskBatch  # noqa: E402
from mtbrl.pipeline.runtime import keep_freed_memory  # noqa: E402

OBS, ACT, K, N = 20, 6, 10, 5_000  # HalfCheetahVel, 10 training tasks, random transitions


def build(preset: str, precision: str, seed: int = 0) -> MBMLDistill:
    cfg = load_preset(preset, "HalfCheetahVel").replace({"distill.precision": precision,
                                                          "distill.reward_threshold": 1e9})
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    batches = MultiTaskBatch([TaskBatch(rng.normal(size=(N, OBS)), rng.uniform(-1, 1, (N, ACT)),
                                        rng.normal(size=N), rng.normal(size=(N, OBS)), np.zeros(N))
                              for _ in range(K)])
    teachers = TeacherStack([BCQ(OBS, ACT, 1.0, cfg.teachers.bcq) for _ in range(K)])
    relabeller = Relabeller([PredictionEnsemble(OBS, ACT, "reward", cfg.teachers.reward_ensemble)
                             for _ in range(K)])
    students = Students(OBS, ACT, 1.0, cfg.distill)
    return MBMLDistill(students, teachers, batches, cfg.distill, "full", list(range(K)), K, seed,
                       relabeller=relabeller)


def bench(preset: str, precision: str, threads: int, runs: int) -> dict:
    torch.set_num_threads(threads)
    algo = build(preset, precision)
    flops = count_flops(algo.train_step)
    seconds = median_time(algo.train_step, runs=runs, warmup=2)
    return {"steps_s": 1 / seconds, "gflop": flops / 1e9, "gflops": flops / seconds / 1e9}


def loss_curve(preset: str, precision: str, threads: int, steps: int) -> list[float]:
    torch.set_num_threads(threads)
    algo = build(preset, precision)
    return [algo.train_step()["loss"] for _ in range(steps)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--loss-steps", type=int, default=300, help="0 skips the bf16 loss check")
    parser.add_argument("--loss-preset", default="paper")
    args = parser.parse_args()
    keep_freed_memory()
    peak32 = matmul_peak_gflops(args.threads, torch.float32)
    peak16 = matmul_peak_gflops(args.threads, torch.bfloat16)
    print(f"torch {torch.__version__}, {args.threads} threads: matmul peak fp32 {peak32:.0f} GFLOP/s, "
          f"bf16 {peak16:.0f} GFLOP/s")
    for preset in ("quickstart", "paper"):
        rates = {}
        for precision in ("fp32", "bf16"):
            r = bench(preset, precision, args.threads, args.runs)
            rates[precision] = r["steps_s"]
            print(f"{preset:>10} {precision}: {r['steps_s']:.3f} steps/s, {r['gflop']:.1f} GFLOP/step, "
                  f"{r['gflops']:.0f} GFLOP/s = {100 * r['gflops'] / peak32:.0f}% of the fp32 peak")
        print(f"{preset:>10} bf16 / fp32 step rate: {rates['bf16'] / rates['fp32']:.2f}x")
    if args.loss_steps:
        lo = max(0, args.loss_steps - 100)
        fp32 = loss_curve(args.loss_preset, "fp32", args.threads, args.loss_steps)
        bf16 = loss_curve(args.loss_preset, "bf16", args.threads, args.loss_steps)
        a, b = np.mean(fp32[lo:]), np.mean(bf16[lo:])
        print(f"{args.loss_preset} mean loss over steps {lo}-{args.loss_steps}: fp32 {a:.4f}, bf16 {b:.4f} "
              f"({100 * abs(b - a) / abs(a):.1f}% apart)")


if __name__ == "__main__":
    main()
