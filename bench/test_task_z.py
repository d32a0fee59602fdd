"""Is it the inference or the policy that falls short on the test tasks? For a finished stage-2 run:
Alg. 5 on the test tasks as it is (z inferred from the episodes the student plays), with z at the
prior mean, with z at the posterior mean of each test task's own SAC batch (the z the encoder gives
that task from data like its training data: the student as good as its inference can make it), and
with z at the posterior mean of the training task nearest in task parameter (the student's decoders
at a z they were trained at). Every variant plays the same episode seeds (`--draws` draws of the
protocol from the run's last evaluation's seed, as `mtbrl evaluate --draws`), so they differ only
in z. A diagnostic of docs/benchmarks.md (issue 15).

The test tasks' batches are stage 0 run on the test split (`mtbrl collect --split test`), made here
first where the workspace lacks them; they do not depend on the run's data seed (`--test-data-seed`).

    python bench/test_task_z.py RUN_DIR [RUN_DIR ...] --root WORKSPACE [--draws 5] [--contexts 20]
        [--show-z]   (RUN_DIR holds config.yaml and policy.pt)

--show-z prints, per training and test task in the order of its parameter, the posterior mean
and std of one context per dimension: which dimensions carry the task parameter in order, which
stay at the prior, and which carry a code per task that does not interpolate.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mtbrl.algos.evaluate import FixedZPolicy, PriorMeanPolicy  # noqa: E402
from mtbrl.config import load_yaml  # noqa: E402
from mtbrl.data import TaskBatch  # noqa: E402
from mtbrl.pipeline.collect import collection_dir, run_collection, split_tasks, task_file  # noqa: E402
from mtbrl.pipeline.eval_queue import evaluation_seed  # noqa: E402
from mtbrl.pipeline.runtime import ensure_ray  # noqa: E402
from mtbrl.pipeline.stage2 import draw_seeds, evaluation_tasks, start_evaluation  # noqa: E402
from mtbrl.pipeline.train_job import load_policy  # noqa: E402


def load_batches(folder: Path, distribution: str, n_tasks: int) -> list[TaskBatch]:
    """The batches of tasks 0..n_tasks-1 of a collection folder, read once for every use."""
    return [TaskBatch.load(task_file(folder, i), distribution) for i in range(n_tasks)]


def posterior_means(policy, batches: list[TaskBatch], size: int, contexts: int,
                    seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Per task's batch: the mean over `contexts` contexts of `size` transitions of the
    encoder's posterior mean, and the std of those means (how much one context moves it)."""
    generator = torch.Generator().manual_seed(seed)
    means, spreads = [], []
    with torch.no_grad():
        for batch in batches:
            draws = torch.stack([policy.infer(batch.sample_context(size, generator)).mean
                                 .reshape(-1) for _ in range(contexts)])
            means.append(draws.mean(0))
            spreads.append(draws.std(0).mean())
    return torch.stack(means), torch.stack(spreads)


def as_vector(task) -> np.ndarray:
    """A task's parameters as one flat vector (a velocity, a goal, a dict of model arrays)."""
    parts = task.values() if isinstance(task, dict) else [task]
    return np.concatenate([np.ravel(np.asarray(v, dtype=float)) for v in parts])


def nearest(tasks: list, to) -> int:
    """The index of the task in `tasks` whose parameters are nearest `to`'s (Euclidean)."""
    return int(np.argmin([np.linalg.norm(as_vector(t) - as_vector(to)) for t in tasks]))


def label(task) -> str:
    if isinstance(task, dict):
        return "(model parameters)"
    return f"{task:.2f}" if isinstance(task, float) else str(np.round(np.asarray(task, float), 2).tolist())


class SnappedPolicy(torch.nn.Module):
    """Alg. 5's inference with its posterior mean moved onto the nearest (Euclidean) of
    `anchors`, the training tasks' z: whether the posterior of the student's own episodes
    picks the right training task, where it lands off the z its decoders were fitted at. The
    first episode (empty context) samples the prior, as in Alg. 5."""

    def __init__(self, policy, anchors: torch.Tensor):
        super().__init__()
        self.policy, self.anchors = policy, anchors

    def infer(self, context: torch.Tensor):
        posterior = self.policy.infer(context)
        if context.numel() == 0:
            return posterior
        j = (self.anchors - posterior.mean.reshape(1, -1)).norm(dim=-1).argmin()
        return type(posterior)(self.anchors[j].reshape(posterior.mean.shape).clone(),
                               torch.zeros_like(posterior.var))

    def act(self, obs: np.ndarray, z: torch.Tensor) -> np.ndarray:
        return self.policy.act(obs, z)


# the variants `--variants` picks from, by key: their label in the printed table
VARIANTS = {"inferred": "inferred (Alg. 5)", "prior": "z at the prior mean",
            "own": "z at the task's own batch", "nearest": "z of the nearest training task",
            "snapped": "inferred, snapped to a training z"}


def show_z(policy, splits: dict, size: int) -> None:
    """One context's posterior (mean, std per dimension) for every task of each split (its
    batches and tasks), in the order of the task parameter (its first component)."""
    generator = torch.Generator().manual_seed(0)
    for split, (batches, tasks) in splits.items():
        for i in np.argsort([as_vector(t)[0] for t in tasks], kind="stable"):
            with torch.no_grad():
                post = policy.infer(batches[int(i)].sample_context(size, generator))
            print(f"    {split} {label(tasks[i]):>6}: mean {np.round(post.mean.reshape(-1).numpy(), 2)} "
                  f"std {np.round(post.var.sqrt().reshape(-1).numpy(), 2)}")


def probe(run_dir: Path, root: Path, draws: int, contexts: int, test_data_seed: int,
          shown: bool = False, keys: list[str] = list(VARIANTS)) -> None:
    cfg = load_yaml(run_dir / "config.yaml").replace({"evaluation.split": "test"})
    policy = load_policy(run_dir).to("cpu")
    test_cfg = cfg.replace({"data_seed": test_data_seed})
    test_dir = collection_dir(root, test_cfg, "test")
    run_collection(test_cfg, test_dir, split="test", show=True)  # reuses what is there
    tests, train = evaluation_tasks(cfg), split_tasks(cfg, "train")
    size = cfg.distill.context_size
    test_batches = load_batches(test_dir, cfg.distribution, len(tests))
    train_batches = load_batches(collection_dir(root, cfg), cfg.distribution, len(train))
    own, own_spread = posterior_means(policy, test_batches, size, contexts)
    train_z, _ = posterior_means(policy, train_batches, size, contexts)
    near = [nearest(train, t) for t in tests]
    print(f"{run_dir.name}: z from {contexts} contexts of {size} transitions per task "
          f"(the training context size); std of one context's posterior mean "
          f"{own_spread.mean():.3f}, across test tasks {own.std(0).mean():.3f}")
    if shown:
        print("  one context's posterior per task (by task parameter)")
        show_z(policy, {"train": (train_batches, train), "test": (test_batches, tests)}, size)
    if draws == 0:
        return
    policies = {
        "inferred": policy,
        "prior": PriorMeanPolicy(policy),
        "own": [FixedZPolicy(policy, z) for z in own],
        "nearest": [FixedZPolicy(policy, train_z[j]) for j in near],
        "snapped": SnappedPolicy(policy, train_z),
    }
    variants = {VARIANTS[k]: policies[k] for k in keys}
    seeds = draw_seeds(evaluation_seed(cfg, cfg.stage2.epochs - 1), draws, cfg.evaluation.episodes)
    pending = {name: [start_evaluation(p, cfg, seed=s) for s in seeds] for name, p in variants.items()}
    table = {}
    for name, evaluations in pending.items():
        returns = np.array([[e.reported_return for e in ev.result()] for ev in evaluations])
        table[name] = returns  # (draws, tasks)
        means = returns.mean(1)
        spread = f" +- {means.std(ddof=1):.1f}" if draws > 1 else ""
        print(f"  {name:<34} {means.mean():8.1f}{spread} over {draws} draws", flush=True)
    print("  per test task (mean over draws): task | nearest training task | "
          + " | ".join(table), flush=True)
    for i, task in enumerate(tests):
        cells = " | ".join(f"{table[name][:, i].mean():.1f}" for name in table)
        print(f"    {label(task)} | {label(train[near[i]])} | {cells}")
    zgap = (own - train_z[near]).norm(dim=-1)
    print(f"  distance of each test task's z to its nearest training task's: "
          f"{', '.join(f'{d:.2f}' for d in zgap)}; between training tasks' z (mean): "
          f"{torch.pdist(train_z).mean():.2f}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+", type=Path)
    parser.add_argument("--root", required=True, type=Path, help="the workspace whose data the runs used")
    parser.add_argument("--draws", type=int, default=5, help="0: only the z (with --show-z)")
    parser.add_argument("--contexts", type=int, default=20)
    parser.add_argument("--test-data-seed", type=int, default=0)
    parser.add_argument("--show-z", action="store_true", help="print each task's posterior per dimension")
    parser.add_argument("--variants", default=",".join(VARIANTS),
                        help=f"which of {', '.join(VARIANTS)} to play (default: all)")
    parser.add_argument("--address", help="Ray cluster address (default: a local cluster)")
    args = parser.parse_args()
    if args.draws < 0 or args.contexts < 1:
        parser.error("--draws must be 0 or more and --contexts 1 or more")
    keys = [k for k in args.variants.split(",") if k]
    if not keys or set(keys) - set(VARIANTS):
        parser.error(f"--variants: expected some of {', '.join(VARIANTS)}, got {args.variants!r}")
    torch.set_num_threads(1)
    ensure_ray(args.address)
    for run_dir in args.run_dirs:
        probe(run_dir, args.root.absolute(), args.draws, args.contexts, args.test_data_seed,
              args.show_z, keys)


if __name__ == "__main__":
    main()
