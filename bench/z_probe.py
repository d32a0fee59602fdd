"""Where does Alg. 5's posterior land on the test tasks? For a finished stage-2 run of the full
model: the posterior mean of 400 transitions of each training task's data, then on each test task
one episode with z = 0 (the prior mean), its return, and the posterior of that episode's
transitions beside the nearest training task's. With --start train, each test task is driven
instead by every training task's posterior mean in turn: the episode's mean x velocity (where the
env reports one) and the training task its posterior lands nearest, a table that shows whether
inference depends on the speed the episode ran at. A diagnostic of docs/benchmarks.md (issue 14).

    python bench/z_probe.py RUN_DIR --root WORKSPACE [--start train]
    (RUN_DIR holds config.yaml and policy.pt)
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mtbrl.algos.evaluate import run_episode  # noqa: E402
from mtbrl.config import load_yaml  # noqa: E402
from mtbrl.data import TaskBatch  # noqa: E402
from mtbrl.envs import make_env, task_set  # noqa: E402
from mtbrl.pipeline.collect import collection_dir, task_file  # noqa: E402
from mtbrl.pipeline.train_job import load_policy  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--root", required=True, help="the workspace whose data the run used")
    parser.add_argument("--transitions", type=int, default=400)
    parser.add_argument("--start", choices=["prior", "train"], default="prior",
                        help="z of the probing episode: the prior mean, or each training task's")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)  # the candidates' noise inside `act`
    run = Path(args.run_dir)
    cfg, policy = load_yaml(run / "config.yaml"), load_policy(run)
    data, train = collection_dir(args.root, cfg), task_set(cfg.distribution, "train")
    generator = torch.Generator().manual_seed(0)
    means = torch.stack([policy.infer(TaskBatch.load(task_file(data, i), cfg.distribution)
                                      .sample_context(args.transitions, generator)).mean
                         for i in range(len(train))])
    print("training tasks' posterior means (by task parameter):")
    for i in np.argsort(train):
        print(f"  {train[i]:.2f}: {np.round(means[i].numpy(), 2)}")
    print(f"  spread across tasks (std per dimension, mean): {means.std(0).mean():.2f}")
    tests = task_set(cfg.distribution, "test")
    if args.start == "train":
        order = np.argsort(train)
        print("test task | start z (training task): mean x velocity -> nearest training task")
        for task in tests:
            env = make_env(cfg.distribution, task=task, horizon=cfg.evaluation.horizon)
            cells = []
            for i in order:
                _, post, speed = episode(env, policy, means[i])
                near = train[int((means - post.mean).norm(dim=-1).argmin())]
                cells.append(f"{train[i]:.2f}: {speed:.2f} -> {near:.2f}")
            print(f"{task:.2f} | " + " | ".join(cells), flush=True)
        return
    for task in tests:
        env = make_env(cfg.distribution, task=task, horizon=cfg.evaluation.horizon)
        total, post, _ = episode(env, policy, torch.zeros(means.shape[1]))
        dist = (means - post.mean).norm(dim=-1)
        print(f"test task {task:.2f}: return {total:.0f} at z = 0; posterior mean "
              f"{np.round(post.mean.numpy(), 2)} (std {post.var.sqrt().mean():.3f}); nearest training "
              f"task {train[int(dist.argmin())]:.2f} at distance {dist.min():.2f}", flush=True)


def episode(env, policy, z: torch.Tensor):
    """One episode with z fixed: (return, posterior of its transitions, mean x velocity or nan)."""
    played = run_episode(policy, env, z, seed=0)
    speeds = [info.get("x_velocity", np.nan) for info in played.infos]
    return (played.total, policy.infer(torch.as_tensor(np.stack(played.transitions))),
            float(np.mean(speeds)))


if __name__ == "__main__":
    main()
