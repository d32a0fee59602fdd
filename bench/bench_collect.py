"""Stage 0 speed, side by side in one run (docs/benchmarks.md): environment steps/s of every
distribution under random actions, and SAC updates/s at the quickstart and paper sizes, as one
lone agent and as 5 agents batched into one model (collect.tasks_per_worker = 5); and what one
stage-0 checkpoint costs (`collect.checkpoint_every`) against the collection steps between two."""

from __future__ import annotations

import os
import sys
import tempfile
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import median_time  # noqa: E402

from mtbrl.algos.online import ReplayBuffer, run_sac  # noqa: E402
from mtbrl.algos.sac import SAC  # noqa: E402
from mtbrl.config import load_preset  # noqa: E402
from mtbrl.data import Transitions  # noqa: E402
from mtbrl.envs import DISTRIBUTIONS, get_distribution, make_env, task_set  # noqa: E402
from mtbrl.pipeline.collect_state import GroupCheckpoint  # noqa: E402


def env_rate(name: str, steps: int = 2000) -> float:
    env = make_env(name, seed=0)
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def sac_rate(preset: str, members: int, updates: int = 50) -> float:
    """Task-updates per second: `members` agents updated together count `members` each."""
    cfg = load_preset(preset, "HalfCheetahVel").collect.sac
    agent = SAC(20, 6, 1.0, cfg, members=members)
    b = cfg.batch_size
    batch = Transitions(torch.randn(members, b, 20), torch.rand(members, b, 6) * 2 - 1,
                        torch.randn(members, b, 1), torch.randn(members, b, 20), torch.zeros(members, b, 1))
    obs = np.random.randn(members, 20)

    def run():
        for _ in range(updates):
            agent.update(batch)
            agent.act(obs)

    return members * updates / median_time(run)


def checkpoint_cost(name: str = "AntDir", members: int = 5, steps: int = 600) -> tuple[float, float]:
    """(seconds per collection step of a quickstart group of `members` batched SACs over `steps`
    steps, seconds of one checkpoint save of that group holding `checkpoint_every` new rows per
    task, as every save but the last writes), measured side by side."""
    cfg = load_preset("quickstart", name).collect
    every = cfg.checkpoint_every
    spec = get_distribution(name)
    envs = [make_env(name, task=t) for t in task_set(name, "train")[:members]]
    agent = SAC(spec.obs_dim, spec.act_dim, spec.max_action, cfg.sac, members=members)
    buffers = [ReplayBuffer(every + steps, spec.obs_dim, spec.act_dim) for _ in envs]
    loops = []
    start = time.perf_counter()
    run_sac(envs, agent, buffers, steps, steps // 3, 1, cfg.sac.batch_size, seeds=list(range(members)),
            checkpoint_every=steps // 2, on_checkpoint=loops.append)
    step_s = (time.perf_counter() - start) / steps
    for buffer in buffers:  # the rows of `every` steps: the collected ones repeated
        while buffer.size < every:
            buffer.extend(buffer.arrays(min(buffer.size, every - buffer.size)))
    with tempfile.TemporaryDirectory() as folder:
        checkpoint = GroupCheckpoint(folder, {"bench": 1})
        start = time.perf_counter()
        checkpoint.save(agent, buffers, loops[-1], 0.0)
        save_s = time.perf_counter() - start
    return step_s, save_s


def main() -> None:
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, 1 thread (as one collection Ray task)")
    for name in DISTRIBUTIONS:
        print(f"env {name:<15} {env_rate(name):8.0f} steps/s (random actions)")
    for preset in ("quickstart", "paper"):
        lone, grouped = sac_rate(preset, 1), sac_rate(preset, 5)
        print(f"SAC {preset:>10}: lone {lone:6.1f} updates/s, 5 batched {grouped:6.1f} task-updates/s "
              f"-> {grouped / lone:.2f}x")
    every = load_preset("quickstart", "AntDir").collect.checkpoint_every
    step_s, save_s = checkpoint_cost()
    print(f"stage-0 checkpoint, AntDir quickstart group of 5 SACs: a save {save_s:.2f} s, "
          f"{every} steps {step_s * every:.0f} s -> {100 * save_s / (step_s * every):.2f}% "
          f"at checkpoint_every {every}")


if __name__ == "__main__":
    main()
