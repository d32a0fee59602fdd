"""Stage 0 and stage 1 time per distribution at a preset's sizes (default quickstart), one Ray task's
work measured in short windows on one thread and extrapolated, to size end-to-end runs.

Stage 0 (one Ray task = `collect.tasks_per_worker` SACs batched): `random_steps` environment steps of
every env, then `sac_steps - random_steps` steps of acting, stepping every env and one batched update.
Stage 1 (one Ray task = `teachers.tasks_per_worker` teachers): `bcq.steps` batched BCQ updates, then per
task the reward ensemble (and, where dynamics differ, the next-state ensemble). Process CPU seconds are
measured (single-threaded, so less sensitive than wall time to other load on a shared machine) and
wall seconds beside them. Not counted: Ray start-up, file writing, the final evaluation rollout.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mtbrl.algos.bcq import BCQ  # noqa: E402
from mtbrl.algos.ensembles import EnsembleTrainer, PredictionEnsemble  # noqa: E402
from mtbrl.algos.online import ReplayBuffer, run_sac  # noqa: E402
from mtbrl.algos.sac import SAC  # noqa: E402
from mtbrl.config import load_preset, to_dict  # noqa: E402
from mtbrl.data import MultiTaskBatch, TaskBatch  # noqa: E402
from mtbrl.envs import DISTRIBUTIONS, get_distribution, make_env, task_set  # noqa: E402


def clock(fn) -> tuple[float, float]:
    cpu, wall = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - cpu, time.perf_counter() - wall


def sac_costs(name: str, cfg, window: int) -> tuple[tuple[float, float], tuple[float, float]]:
    """Seconds (cpu, wall) per step of the group: random-action phase, then the SAC phase."""
    spec, c = get_distribution(name), cfg.collect
    m = max(1, c.tasks_per_worker)
    tasks = (task_set(name, "train") * m)[:m]
    envs = [make_env(name, task=t, horizon=c.horizon, **to_dict(cfg.env)) for t in tasks]
    agent = SAC(spec.obs_dim, spec.act_dim, spec.max_action, c.sac, members=m)
    warm = max(window, c.sac.batch_size)
    buffers = [ReplayBuffer(2 * warm + window, spec.obs_dim, spec.act_dim) for _ in tasks]
    args = dict(updates_per_step=c.updates_per_step, batch_size=c.sac.batch_size, seeds=list(range(m)),
                generator=torch.Generator().manual_seed(0))
    rand = clock(lambda: run_sac(envs, agent, buffers, warm, warm, **args))
    both = clock(lambda: run_sac(envs, agent, buffers, warm + window, warm, **args))
    per_random = tuple(r / warm for r in rand)
    return per_random, tuple((b - r) / window for b, r in zip(both, rand))


def random_batch(spec, n: int, rng) -> TaskBatch:
    return TaskBatch(rng.normal(size=(n, spec.obs_dim)), rng.uniform(-1, 1, (n, spec.act_dim)),
                     rng.normal(size=n), rng.normal(size=(n, spec.obs_dim)), np.zeros(n))


def teacher_costs(name: str, cfg, window: int) -> dict[str, tuple[float, float]]:
    """Seconds (cpu, wall) per step: batched BCQ (the group), one task's reward / next-state ensemble."""
    spec, t = get_distribution(name), cfg.teachers
    m = max(1, t.tasks_per_worker)
    rng = np.random.default_rng(0)
    n = cfg.collect.interactions
    batches = [random_batch(spec, n, rng) for _ in range(m)]
    generator = torch.Generator().manual_seed(0)
    agent = BCQ(spec.obs_dim, spec.act_dim, spec.max_action, t.bcq, members=m)
    multi = MultiTaskBatch(batches)
    out = {"bcq": clock(lambda: [agent.update(multi.sample(t.bcq.batch_size, generator))
                                 for _ in range(window)])}
    kinds = ["reward_ensemble"] + (["next_state_ensemble"] if spec.differs_in == "dynamics" else [])
    for kind in kinds:
        target = "reward" if kind == "reward_ensemble" else "next_state"
        trainer = EnsembleTrainer(PredictionEnsemble(spec.obs_dim, spec.act_dim, target, getattr(t, kind)),
                                  batches[0])
        out[kind] = clock(lambda: [trainer.update(generator) for _ in range(window)])
    return {k: (cpu / window, wall / window) for k, (cpu, wall) in out.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--preset", default="quickstart")
    parser.add_argument("--window", type=int, default=300, help="steps measured per phase")
    parser.add_argument("--distributions", nargs="*", default=list(DISTRIBUTIONS))
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, 1 thread; preset {args.preset}; window {args.window} steps; "
          "seconds as CPU (wall)")
    for name in args.distributions:
        cfg = load_preset(args.preset, name)
        c, t = cfg.collect, cfg.teachers
        (r_cpu, r_wall), (s_cpu, s_wall) = sac_costs(name, cfg, args.window)
        sac_steps = c.sac_steps - c.random_steps
        stage0 = (c.random_steps * r_cpu + sac_steps * s_cpu, c.random_steps * r_wall + sac_steps * s_wall)
        costs = teacher_costs(name, cfg, args.window)
        group = max(1, t.tasks_per_worker)
        stage1 = [t.bcq.steps * costs["bcq"][i] + group * sum(
            getattr(t, k).steps * costs[k][i] for k in costs if k != "bcq") for i in (0, 1)]
        print(f"{name:<15} stage 0: {1e3 * r_cpu:6.2f} ms/random step, {1e3 * s_cpu:6.2f} ms/SAC step "
              f"({c.tasks_per_worker} tasks) -> {stage0[0] / 60:6.1f} min CPU ({stage0[1] / 60:6.1f} wall) "
              f"per group of {c.tasks_per_worker} tasks x {c.sac_steps} steps")
        parts = ", ".join(f"{k} {1e3 * v[0]:.2f} ms/step" for k, v in costs.items())
        print(f"{'':<15} stage 1: {parts} -> {stage1[0] / 60:6.1f} min CPU ({stage1[1] / 60:6.1f} wall) "
              f"per group of {group} teachers (BCQ {t.bcq.steps} steps, "
              + ", ".join(f"{k} {getattr(t, k).steps}" for k in costs if k != "bcq") + ")", flush=True)


if __name__ == "__main__":
    main()
