"""Relabelling speed (Alg. 3 inside one distillation step): K reward ensembles relabel the K x
N_context context transitions of every task, three ways side by side in one run:

- a loop over the K ensembles (`PredictionEnsemble.mean_std`, each copying its input E times);
- the stacked module with its earlier output layer (a (K, M, E, H) multiply-and-sum and an
  expanded-bias baddbmm), written out here as the reference;
- the stacked module as it is (`Relabeller`: two bmm, no (K, M, E, H) temporary).

Prints milliseconds per relabelling (median of 20 after warm-up) and the ratios, at the
quickstart sizes (10 members of one hidden layer of 64) with K = 10, N_context = 64, 1 thread.
"""

from __future__ import annotations

import argparse
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import median_time  # noqa: E402

from mtbrl.algos.ensembles import PredictionEnsemble, Relabeller  # noqa: E402
from mtbrl.config import load_preset  # noqa: E402
from mtbrl.pipeline.runtime import keep_freed_memory  # noqa: E402

OBS, ACT = 20, 6  # HalfCheetahVel


def multiply_and_sum(stacked, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The earlier output layer of a width-1 stacked ensemble, kept here as the reference."""
    k, e = stacked.k, stacked.e
    x = torch.cat([obs, action], dim=-1)
    x = (x.unsqueeze(0) - stacked.x_norm_mean[:, 0]) / stacked.x_norm_std[:, 0]
    h = torch.baddbmm(stacked.b0, x, stacked.w0).relu_().view(k, x.shape[1], e, -1)
    last = stacked.rest[-1]
    y = (h * last.weight.view(k, 1, e, -1)).sum(-1) + last.bias.view(k, 1, e)
    y = y.permute(0, 2, 1).unsqueeze(-1) * stacked.y_norm_std + stacked.y_norm_mean
    return y.mean(1), y.std(1, unbiased=False)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=10)
    parser.add_argument("--context", type=int, default=64)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    keep_freed_memory()
    torch.manual_seed(0)
    cfg = load_preset("quickstart", "HalfCheetahVel").teachers.reward_ensemble
    ensembles = [PredictionEnsemble(OBS, ACT, "reward", cfg) for _ in range(args.tasks)]
    relabeller = Relabeller(ensembles)
    m = args.tasks * args.context
    obs, act, nxt = torch.randn(m, OBS), torch.randn(m, ACT), torch.randn(m, OBS)
    with torch.no_grad():
        ref_mean, ref_std = multiply_and_sum(relabeller.reward, obs, act)
        mean, _, _ = relabeller(obs, act, nxt, 0.05)
        loop_mean = torch.stack([e.mean_std(obs, act)[0] for e in ensembles])
        gap = max((mean - ref_mean).abs().max().item(), (mean - loop_mean).abs().max().item())
        timings = {
            "loop over K ensembles": median_time(lambda: [e.mean_std(obs, act) for e in ensembles],
                                                 runs=20, warmup=3),
            "stacked, multiply-and-sum": median_time(lambda: multiply_and_sum(relabeller.reward, obs, act),
                                                     runs=20, warmup=3),
            "stacked, two bmm (current)": median_time(lambda: relabeller(obs, act, nxt, 0.05),
                                                      runs=20, warmup=3),
        }
    print(f"{args.tasks} reward ensembles of {cfg.members} x {list(cfg.hidden)} relabelling {m} transitions, "
          f"{args.threads} thread(s); largest difference between the three: {gap:.1e}")
    current = timings["stacked, two bmm (current)"]
    for name, seconds in timings.items():
        print(f"  {name:>28}: {1e3 * seconds:6.2f} ms  ({seconds / current:.2f}x the current)")


if __name__ == "__main__":
    main()
