"""Where does Alg. 5's posterior land on the test tasks? For a finished stage-2 run of the full
model: the posterior mean of 400 transitions of each training task's data, then on each test task
one episode with z = 0 (the prior mean), its return, and the posterior of that episode's
transitions beside the nearest training task's. A diagnostic of docs/benchmarks.md (issue 14).

    python bench/z_probe.py RUN_DIR --root WORKSPACE   (RUN_DIR holds config.yaml and policy.pt)
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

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
    for task in task_set(cfg.distribution, "test"):
        env = make_env(cfg.distribution, task=task, horizon=cfg.evaluation.horizon)
        obs, _ = env.reset(seed=0)
        z, done, total, transitions = torch.zeros(means.shape[1]), False, 0.0, []
        while not done:
            action = policy.act(obs, z)
            nxt, reward, terminated, truncated, _ = env.step(action)
            transitions.append(np.concatenate([obs, action, [reward], nxt]).astype(np.float32))
            obs, total, done = nxt, total + float(reward), terminated or truncated
        post = policy.infer(torch.as_tensor(np.stack(transitions)))
        dist = (means - post.mean).norm(dim=-1)
        print(f"test task {task:.2f}: return {total:.0f} at z = 0; posterior mean "
              f"{np.round(post.mean.numpy(), 2)} (std {post.var.sqrt().mean():.3f}); nearest training "
              f"task {train[int(dist.argmin())]:.2f} at distance {dist.min():.2f}", flush=True)


if __name__ == "__main__":
    main()
