"""Does the full model's G_D use z? Trains a distillation in-process and, every --every steps,
prints G_D's held-out per-dimension error against the teachers' decoders with z the posterior
mean and with z a posterior sample, and how far apart the tasks' posteriors are: the std of the
posterior means across 5 contexts of one task ("within") against across tasks ("between"), and
the posterior's own std (what a sample adds). A diagnostic of docs/benchmarks.md; compare the
error with bench/fit_generator.py's G given a one-hot, the task parameter, or no task.

    python bench/diagnose_z.py --root WORKSPACE [--steps 2000] [--set distill.lr=3e-3]
        [--set distill.kl_reduction=mean] [--evaluate 0,4,5] [--split train]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import decoder_targets, workspace_algorithm  # noqa: E402

from mtbrl.algos.evaluate import evaluate_task  # noqa: E402
from mtbrl.data import TaskStreams  # noqa: E402
from mtbrl.envs import make_env, task_set  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True, help="workspace with stages 0-1 of the preset")
    parser.add_argument("--preset", default="quickstart")
    parser.add_argument("--distribution", default="HalfCheetahVel")
    parser.add_argument("--method", default="full", choices=("full", "no_relabelling", "no_triplet", "neither"))
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--every", type=int, default=500)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--evaluate", default="", help="then Alg. 5 on these tasks, e.g. 0,4,5")
    parser.add_argument("--split", default="test", choices=("train", "test", "ood"),
                        help="the task set --evaluate indexes (train: beside each task's own teacher)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg, keys, algo = workspace_algorithm(args.root, args.preset, args.distribution, args.set,
                                          method=args.method)
    k = len(keys)
    held = TaskStreams(algo.batches, range(k), seed=99)
    obs, nu, a_hat = decoder_targets(algo.teachers, held, k, 256)
    context = held.sample(128).context().reshape(k, 128, -1)
    small = [held.sample(64).context().reshape(k, 64, -1) for _ in range(5)]
    start, history = time.time(), []
    for step in range(1, args.steps + 1):
        history.append(algo.train_step())
        if step % args.every:
            continue
        s = algo.students
        with torch.no_grad():
            post = s.encoder(context)
            errors = {}
            for name, z in (("mean z", post.mean), ("sampled z", post.rsample(torch.randn_like(post.mean)))):
                errors[name] = (s.generate(obs, nu, z[:, None].expand(k, 256, -1)) - a_hat).square().mean().item()
            means = torch.stack([s.encoder(c).mean for c in small])  # (5, K, L)
        recent = {m: np.mean([h[m] for h in history[-args.every:]]) for m in ("g_loss", "q_loss", "kl")}
        print(f"step {step} ({time.time() - start:.0f} s): G_D per-dimension error {errors['mean z']:.4f} "
              f"(mean z), {errors['sampled z']:.4f} (sampled z); posterior means within a task "
              f"{means.std(0).mean():.3f}, between tasks {means.mean(0).std(0).mean():.3f}, posterior std "
              f"{post.var.sqrt().mean():.3f}; " + ", ".join(f"{m} {v:.3f}" for m, v in recent.items()), flush=True)
    policy = algo.policy()
    tests = task_set(args.distribution, args.split)
    for i in [int(t) for t in args.evaluate.split(",") if t]:
        task = tests[i]
        result = evaluate_task(policy, make_env(args.distribution, task=task), cfg.evaluation.episodes,
                               cfg.evaluation.report_from, seed=1000 * i)
        print(f"{args.split} task {i} {task}: episodes {[round(r) for r in result.episode_returns]}, "
              f"reported {result.reported_return:.1f}", flush=True)


if __name__ == "__main__":
    main()
