"""Stage 1 speed, measured side by side in one run on this machine (docs/benchmarks.md).

(a) the 20-member reward ensemble update: one batched module vs a Python loop of 20 modules,
    each with its own optimiser;
(b) K BCQ teachers at the reference sizes: as the pipeline trains them (one Ray task per teacher)
    vs a plain loop over K separate models in one 2-thread process;
(c) achieved GFLOP/s of one BCQ update (torch.utils.flop_counter over the whole step) vs this
    CPU's fp32 matmul peak, measured here;
(d) on each `--device`: K BCQ teachers batched into one K-member model (what stage 1 trains on a
    GPU by default) vs a loop over K lone models on the same device, teacher-steps/s and the
    batched update's fraction of the device's fp32 (TF32 on CUDA) matmul peak.

    python bench/bench_teachers.py --device cpu cuda
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import count_flops, matmul_peak_gflops, median_time  # noqa: E402

from mtbrl.algos.bcq import BCQ  # noqa: E402
from mtbrl.config import BCQConfig  # noqa: E402
from mtbrl.data import Transitions  # noqa: E402
from mtbrl.nets import MLP, EnsembleMLP, resolve_device  # noqa: E402

OBS, ACT = 20, 6  # HalfCheetahVel


def random_batch(n: int, lead: tuple[int, ...] = (), device: torch.device | str = "cpu") -> Transitions:
    return Transitions(torch.randn(*lead, n, OBS), torch.rand(*lead, n, ACT) * 2 - 1,
                       torch.randn(*lead, n, 1), torch.randn(*lead, n, OBS),
                       torch.zeros(*lead, n, 1)).to(device)


def bench_ensemble(members: int, threads: int, steps: int) -> dict:
    torch.set_num_threads(threads)
    hidden, batch = (128,), 128
    ens = EnsembleMLP(members, OBS + ACT, hidden, 1)
    ens_opt = torch.optim.Adam(ens.parameters(), lr=3e-4)
    loop = [MLP(OBS + ACT, hidden, 1) for _ in range(members)]
    loop_opts = [torch.optim.Adam(m.parameters(), lr=3e-4) for m in loop]
    x, y = torch.randn(members, batch, OBS + ACT), torch.randn(members, batch, 1)

    def batched():
        for _ in range(steps):
            loss = (ens(x) - y).square().mean()
            ens_opt.zero_grad()
            loss.backward()
            ens_opt.step()

    def looped():
        for _ in range(steps):
            for i, (m, opt) in enumerate(zip(loop, loop_opts)):
                loss = (m(x[i]) - y[i]).square().mean()
                opt.zero_grad()
                loss.backward()
                opt.step()

    t_batched, t_loop = median_time(batched), median_time(looped)
    return {"batched_steps_s": steps / t_batched, "loop_steps_s": steps / t_loop,
            "speedup": t_loop / t_batched}


def reference_cfg() -> BCQConfig:
    return BCQConfig()  # 400-300 actor and critics, 750-750 VAE, batch 100


def _bcq_steps(steps: int, seed: int) -> float:
    torch.manual_seed(seed)
    agent = BCQ(OBS, ACT, 1.0, reference_cfg())
    batch = random_batch(100)
    start = time.perf_counter()
    for _ in range(steps):
        agent.update(batch)
    return time.perf_counter() - start


def bench_teachers_ray(k: int, steps: int, runs: int) -> dict:
    import ray

    from mtbrl.pipeline.runtime import ensure_ray, set_torch_threads

    ensure_ray()

    @ray.remote(num_cpus=1)
    def teacher(seed):
        set_torch_threads()
        return _bcq_steps(steps, seed)

    def run_ray():
        ray.get([teacher.remote(i) for i in range(k)])

    def run_loop():
        torch.set_num_threads(2)
        agents = [BCQ(OBS, ACT, 1.0, reference_cfg()) for _ in range(k)]
        batch = random_batch(100)
        for _ in range(steps):
            for agent in agents:
                agent.update(batch)

    t_ray = median_time(run_ray, runs=runs)
    t_loop = median_time(run_loop, runs=runs)
    return {"ray_steps_s": k * steps / t_ray, "loop_steps_s": k * steps / t_loop,
            "speedup": t_loop / t_ray}


def bench_bcq_flops(threads: int) -> dict:
    torch.set_num_threads(threads)
    agent = BCQ(OBS, ACT, 1.0, reference_cfg())
    batch = random_batch(100)
    flops = count_flops(lambda: agent.update(batch))
    seconds = median_time(lambda: [agent.update(batch) for _ in range(20)]) / 20
    peak = matmul_peak_gflops(threads)
    achieved = flops / seconds / 1e9
    return {"gflop_per_step": flops / 1e9, "steps_s": 1 / seconds, "achieved_gflops": achieved,
            "peak_gflops": peak, "fraction_of_peak": achieved / peak}


def bench_batched_teachers(k: int, device: torch.device, threads: int, steps: int) -> dict:
    """K teachers as one K-member BCQ vs K lone BCQs updated in turn, both on `device`."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    batched = BCQ(OBS, ACT, 1.0, reference_cfg(), members=k, device=device)
    lone = [BCQ(OBS, ACT, 1.0, reference_cfg(), device=device) for _ in range(k)]
    batch_k, batch_1 = random_batch(100, (k,), device), random_batch(100, (), device)
    batched.update(batch_k)
    flops = count_flops(lambda: batched.update(batch_k))
    t_batched = median_time(lambda: [batched.update(batch_k) for _ in range(steps)],
                            runs=3, device=device) / steps
    t_loop = median_time(lambda: [a.update(batch_1) for _ in range(steps) for a in lone],
                         runs=3, device=device) / steps
    peak = matmul_peak_gflops(threads, device=device)
    return {"batched": k / t_batched, "loop": k / t_loop, "speedup": t_loop / t_batched,
            "gflop": flops / 1e9, "gflops": flops / t_batched / 1e9, "peak": peak}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    parser.add_argument("--device", nargs="+", default=["cpu"], help="(d) on each: cpu, cuda, ...")
    parser.add_argument("--only-batched", action="store_true", help="(d) only")
    parser.add_argument("--k", type=int, default=10, help="teachers in (d)")
    args = parser.parse_args()
    steps = 20 if args.quick else 100
    print(f"torch {torch.__version__}, {os.cpu_count()} CPUs")
    if not args.only_batched:
        run_cpu_comparisons(args, steps)
    for spec in args.device:
        device = resolve_device(spec)
        for threads in ((1, 2) if device.type == "cpu" else (2,)):
            d = bench_batched_teachers(args.k, device, threads, 5 if args.quick else 20)
            where = f"{device}, {threads} thread(s)" if device.type == "cpu" else str(device)
            fp32 = "TF32" if device.type == "cuda" else "fp32"
            print(f"(d) {args.k} BCQ teachers (reference sizes) on {where}: one {args.k}-member "
                  f"model {d['batched']:.1f} teacher-steps/s vs a loop of {args.k} models "
                  f"{d['loop']:.1f} -> {d['speedup']:.2f}x; batched update {d['gflop']:.1f} GFLOP, "
                  f"{d['gflops']:.0f} GFLOP/s = {100 * d['gflops'] / d['peak']:.0f}% of the "
                  f"{fp32} matmul peak {d['peak']:.0f} GFLOP/s")


def run_cpu_comparisons(args, steps: int) -> None:
    for threads in (1, 2):
        e = bench_ensemble(20, threads, steps)
        print(f"(a) 20-member ensemble update, {threads} thread(s): batched {e['batched_steps_s']:.0f} "
              f"steps/s vs loop of 20 modules {e['loop_steps_s']:.1f} steps/s -> {e['speedup']:.1f}x")
    t = bench_teachers_ray(10, 10 if args.quick else 40, runs=5)
    print(f"(b) 10 BCQ teachers (reference sizes): one Ray task per teacher {t['ray_steps_s']:.1f} "
          f"teacher-steps/s vs a loop in one 2-thread process {t['loop_steps_s']:.1f} -> "
          f"{t['speedup']:.2f}x")
    for threads in (1, 2):
        f = bench_bcq_flops(threads)
        print(f"(c) BCQ update, {threads} thread(s): {f['gflop_per_step']:.2f} GFLOP/step, "
              f"{f['steps_s']:.1f} steps/s = {f['achieved_gflops']:.1f} GFLOP/s vs fp32 matmul peak "
              f"{f['peak_gflops']:.1f} GFLOP/s ({100 * f['fraction_of_peak']:.0f}%)")


if __name__ == "__main__":
    main()
