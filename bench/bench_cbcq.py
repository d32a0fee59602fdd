"""Contextual BCQ's training step at a preset's size: the VAE in fp32 against `vae_precision: bf16`
(the VAE under bf16 autocast, critics and perturbation in fp32), side by side in one run
(docs/benchmarks.md).

Both variants start from the same weights and data (K = 10 tasks of random transitions of the
distribution's shapes) and are timed in turns, `--rounds` rounds of `--steps` steps each, so
that a neighbour's load falls on both; prints the median seconds per step of each and the ratio.
Then the largest difference between the two VAEs' decoded actions for the same inputs (the
weights of the fp32 run), the rounding bf16 adds to the candidates.

With `--compare threads` it times instead the preset's own step (`vae_precision` resolved for
this CPU) on 1 thread against `--threads` threads, in turns in one process: what a sweep's
`cpus_per_worker: {contextual_bcq: N}` buys.

    python bench/bench_cbcq.py                           # quickstart, HalfCheetahVel, 1 thread
    python bench/bench_cbcq.py --distribution AntDir --threads 2
    python bench/bench_cbcq.py --distribution UmazeGoal-M --compare threads --threads 2
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mtbrl.algos.contextual_bcq import ContextualBCQ  # noqa: E402
from mtbrl.config import load_preset  # noqa: E402
from mtbrl.data import MultiTaskBatch, TaskBatch  # noqa: E402
from mtbrl.envs import get_distribution  # noqa: E402

K, N = 10, 5_000


def build(cfg, obs: int, act: int, seed: int = 0) -> ContextualBCQ:
    rng = np.random.default_rng(seed)
    batches = MultiTaskBatch([TaskBatch(rng.normal(size=(N, obs)), rng.uniform(-1, 1, (N, act)),
                                        rng.normal(size=N), rng.normal(size=(N, obs)), np.zeros(N))
                              for _ in range(K)], "cpu")
    torch.manual_seed(seed)
    return ContextualBCQ(obs, act, 1.0, cfg.teachers.bcq, cfg.contextual_bcq, cfg.distill.latent_dim,
                         cfg.distill.encoder_hidden, batches, seed)


def median_step(variants: dict, steps: int, rounds: int, before=lambda key: None) -> dict:
    """Median seconds per training step of each variant, timed in turns (`rounds` rounds of
    `steps` steps, after one warm-up step each); `before(key)` runs before each variant's turn."""
    times: dict = {key: [] for key in variants}
    for key, algo in variants.items():
        before(key)
        algo.train_step()  # warm-up
    for _ in range(rounds):
        for key, algo in variants.items():
            before(key)
            start = time.perf_counter()
            for _ in range(steps):
                algo.train_step()
            times[key].append((time.perf_counter() - start) / steps)
    return {key: statistics.median(t) for key, t in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="quickstart")
    parser.add_argument("--distribution", default="HalfCheetahVel")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--compare", choices=("precision", "threads"), default="precision")
    args = parser.parse_args()
    spec = get_distribution(args.distribution)
    cfg = load_preset(args.preset, args.distribution)
    if args.compare == "threads":
        compare_threads(cfg, spec, args)
        return
    torch.set_num_threads(args.threads)
    variants = {p: build(cfg.replace({"contextual_bcq.vae_precision": p}), spec.obs_dim, spec.act_dim)
                for p in ("fp32", "bf16")}
    med = median_step(variants, args.steps, args.rounds)
    c = cfg.contextual_bcq
    print(f"Contextual BCQ step, {args.preset} preset on {args.distribution} (VAE {list(c.vae_hidden)}, "
          f"critics {list(c.critic_hidden)}, {c.batch_size} x {K} transitions, "
          f"{cfg.teachers.bcq.n_candidates} candidates), {args.threads} thread(s), "
          f"median of {args.rounds} rounds of {args.steps} steps:")
    for p, t in med.items():
        print(f"  vae_precision {p}: {t * 1e3:.1f} ms/step")
    print(f"  fp32 / bf16: {med['fp32'] / med['bf16']:.2f}x")
    vae = variants["fp32"].bcq.vae
    low = copy.deepcopy(vae)
    low.precision = "bf16"
    cond = torch.randn(4096, spec.obs_dim + cfg.distill.latent_dim)
    nu = torch.randn(4096, vae.latent_dim).clamp(-0.5, 0.5)
    with torch.no_grad():
        diff = (vae.decode(cond, nu) - low.decode(cond, nu)).abs()
    print(f"  decoded actions, bf16 against fp32 (same weights, 4,096 inputs): max |diff| "
          f"{diff.max():.4f}, mean {diff.mean():.5f} (actions in [-1, 1])")


def compare_threads(cfg, spec, args) -> None:
    """The preset's step on 1 thread and on args.threads threads, timed in turns."""
    variants = {n: build(cfg, spec.obs_dim, spec.act_dim) for n in (1, args.threads)}
    med = median_step(variants, args.steps, args.rounds, before=torch.set_num_threads)
    print(f"Contextual BCQ step, {args.preset} preset on {args.distribution} (vae_precision "
          f"{cfg.contextual_bcq.vae_precision}: {variants[1].bcq.vae.precision} here), median of "
          f"{args.rounds} rounds of {args.steps} steps:")
    for n, t in med.items():
        print(f"  {n} thread(s): {t * 1e3:.1f} ms/step")
    print(f"  1 / {args.threads} threads: {med[1] / med[args.threads]:.2f}x")


if __name__ == "__main__":
    main()
