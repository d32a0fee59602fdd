"""The stage-1 teachers of a workspace on their own tasks, beside a random and a zero-action
policy: return, mean |v - g| and the share of steps spent upside down per HalfCheetahVel task,
with the share of the task's data that is upside down (docs/benchmarks.md).

Upside down: the torso's pitch (observation 1, the root hinge angle, which has no limit) more than
90 degrees from upright, cos(pitch) < 0. A cheetah on its back cannot right itself and scores as
standing still for the rest of the episode.

  python bench/eval_teachers.py --root WS --data-seed 0 [--set teachers.bcq.steps=20000]
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mtbrl.cli import apply_sets  # noqa: E402
from mtbrl.config import load_preset, to_dict  # noqa: E402
from mtbrl.envs import make_env, task_set  # noqa: E402
from mtbrl.pipeline.artifacts import ArtifactStore  # noqa: E402
from mtbrl.data import TaskBatch, read_metadata  # noqa: E402
from mtbrl.pipeline.collect import collection_dir, task_file  # noqa: E402
from mtbrl.pipeline.stage2 import load_bcq  # noqa: E402
from mtbrl.pipeline.teachers import teacher_keys  # noqa: E402


def upside_down(obs: np.ndarray) -> np.ndarray:
    """Whether the torso's pitch (observation 1) is more than 90 degrees from upright."""
    return np.cos(obs[..., 1]) < 0


def run(env, policy, episodes: int, seed: int) -> tuple[float, float, float]:
    """Mean return, mean |v - g| and the share of steps upside down over `episodes` episodes."""
    returns, errors, flipped = [], [], []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        done, total, err, down, n = False, 0.0, 0.0, 0, 0
        while not done:
            obs, r, terminated, truncated, info = env.step(policy(obs))
            total, err, n = total + r, err + abs(info["velocity"] - info["goal_velocity"]), n + 1
            down += bool(upside_down(obs))
            done = terminated or truncated
        returns.append(total)
        errors.append(err / n)
        flipped.append(down / n)
    return float(np.mean(returns)), float(np.mean(errors)), float(np.mean(flipped))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--root", required=True)
    parser.add_argument("--preset", default="quickstart")
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--data-seed", type=int, default=0)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="the teachers' config as it was trained, e.g. teachers.bcq.steps=20000")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = load_preset(args.preset, "HalfCheetahVel", data_seed=args.data_seed)
    cfg = apply_sets(cfg, args.set)
    data = collection_dir(args.root, cfg)
    store = ArtifactStore(args.root)
    print("| task | g | random return (|v-g|) | zero action | SAC data, final | data upside down | "
          "BCQ teacher | teacher upside down |")
    print("|---|---|---|---|---|---|---|---|")
    rows = []
    keys = teacher_keys(cfg, data)  # the teachers' keys depend on their batched groups
    for i, g in enumerate(task_set("HalfCheetahVel", "train")[: cfg.n_train_tasks or None]):
        meta = read_metadata(task_file(data, i))
        down = float(upside_down(TaskBatch.load(task_file(data, i), "HalfCheetahVel").obs.numpy()).mean())
        teacher = load_bcq(store, keys[i]["bcq"], cfg)
        env = make_env("HalfCheetahVel", task=g, horizon=cfg.evaluation.horizon, **to_dict(cfg.env))
        env.action_space.seed(i)
        r = run(env, lambda o: env.action_space.sample(), args.episodes, 100)
        z = run(env, lambda o: np.zeros(6, np.float32), args.episodes, 100)
        b = run(env, teacher.act, args.episodes, 100)
        rows.append((r, z, b, (meta["final_return"], down)))
        print(f"| {i} | {g:.2f} | {r[0]:.0f} ({r[1]:.2f}) | {z[0]:.0f} ({z[1]:.2f}) | "
              f"{meta['final_return']:.0f} | {down:.0%} | {b[0]:.0f} ({b[1]:.2f}) | {b[2]:.0%} |")
    mean = lambda k, j: np.mean([row[k][j] for row in rows])  # noqa: E731
    print(f"| mean | | {mean(0, 0):.0f} ({mean(0, 1):.2f}) | {mean(1, 0):.0f} ({mean(1, 1):.2f}) | "
          f"{mean(3, 0):.0f} | {mean(3, 1):.0%} | {mean(2, 0):.0f} ({mean(2, 1):.2f}) | "
          f"{mean(2, 2):.0%} |")
    beats = sum(row[2][0] > max(row[0][0], row[1][0]) for row in rows)
    print(f"BCQ beats both the random and the zero-action policy on {beats} of {len(rows)} tasks")


if __name__ == "__main__":
    main()
