"""Transfer (Alg. 8-9, appendix J) as Ray remote tasks, one per (test task, method, seed);
learning curves (return against environment steps) go to the results table."""

from __future__ import annotations

import json
from pathlib import Path

import ray

from mtbrl.algos.transfer import transfer_run
from mtbrl.config import ExperimentConfig, to_dict
from mtbrl.envs import make_env, task_set
from mtbrl.pipeline import results
from mtbrl.pipeline.progress import wait_with_progress
from mtbrl.pipeline.runtime import ensure_ray, set_torch_threads


@ray.remote(num_cpus=1)
def _transfer_remote(policy, distribution, task, cfg, q_hidden, method, seed, horizon, env_options):
    set_torch_threads()
    import mtbrl.envs  # noqa: F401

    env = make_env(distribution, task=task, horizon=horizon, **env_options)
    return transfer_run(method, env, cfg, q_hidden, seed, students=policy)


def transfer_tasks(cfg: ExperimentConfig) -> list:
    tasks = task_set(cfg.distribution, cfg.evaluation.split)
    return tasks[: cfg.transfer.max_tasks] if cfg.transfer.max_tasks else tasks


def run_transfer(cfg: ExperimentConfig, policy, table: str | Path, ident: dict,
                 address: str | None = None, show: bool = True, cpus: float = 1.0) -> list[dict]:
    """Every transfer method on every test task; rows upserted into `table` as curves finish.

    `cpus` per run: inside a Tune trial (which already holds its CPU) runs take 0, so they fit
    in the trial's placement group instead of waiting for CPUs that trials hold."""
    ensure_ray(address)
    ref = ray.put(policy)
    jobs = [(i, task, method) for i, task in enumerate(transfer_tasks(cfg))
            for method in cfg.transfer.methods]
    refs = [_transfer_remote.options(num_cpus=cpus).remote(
                ref if method == "mbml_init" else None, cfg.distribution, task,
                                    cfg.transfer, cfg.distill.q_hidden, method,
                                    cfg.seed * 7919 + 31 * i, cfg.evaluation.horizon,
                                    to_dict(cfg.env))
            for i, task, method in jobs]
    all_rows: list[dict] = []

    def on_result(key, curve):
        i, task, method = jobs[key]
        rows = curve_rows(ident, i, task, cfg.evaluation.split, curve)
        results.upsert(table, rows)
        all_rows.extend(rows)
        return (f"  transfer {method} on test task {i}: return {curve['returns'][0]:.1f} -> "
                f"{curve['returns'][-1]:.1f} after {curve['env_steps'][-1]} env steps")

    wait_with_progress(refs, None, total=len(refs), desc=f"transfer {cfg.distribution}",
                       unit="run", on_result=on_result, show=show)
    return all_rows


def curve_rows(ident: dict, task_index: int, task, split: str, curve: dict) -> list[dict]:
    return [{**ident, "kind": "transfer", "method": curve["method"], "env_steps": step,
             "wall_s": wall, "split": split, "task_index": task_index, "task": json.dumps(task),
             "return": ret}
            for step, ret, wall in zip(curve["env_steps"], curve["returns"], curve["wall_s"])]
