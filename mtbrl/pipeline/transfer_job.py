"""Transfer (Alg. 8-9, appendix J) as Ray remote tasks, one per (test task, method), 1 CPU each;
learning curves (return against environment steps) go to the results table as they finish.

With a cache (`store`), each curve is kept under a key of exactly what its method reads
(`curve_key`), so SAC from scratch, which no transfer setting of a sweep changes, runs once for
all the trials that differ only in such settings. A trial takes a curve's lock before running
it; a curve another trial is running is waited for (its lock) once the trial's own are done.
"""

from __future__ import annotations

import fcntl
import json
import os
from contextlib import contextmanager
from pathlib import Path

import ray

from mtbrl.algos.transfer import CURVE_VERSION, method_sac_config, transfer_run
from mtbrl.config import ExperimentConfig, stable_hash, to_dict
from mtbrl.envs import make_env, task_set
from mtbrl.pipeline import results
from mtbrl.pipeline.artifacts import ArtifactStore
from mtbrl.pipeline.progress import wait_with_progress
from mtbrl.pipeline.runtime import ensure_ray, gpu_request, set_torch_threads, task_device

CURVE = "transfer_curve"  # the artifact kind of a cached learning curve


@ray.remote(num_cpus=1)
def _transfer_remote(policy, distribution, task, cfg, q_hidden, method, seed, horizon, env_options,
                     device):
    set_torch_threads()
    import mtbrl.envs  # noqa: F401

    env, eval_env = (make_env(distribution, task=task, horizon=horizon, **env_options)
                     for _ in range(2))
    return transfer_run(method, env, cfg, q_hidden, seed, students=policy,
                        device=task_device(device), eval_env=eval_env)


def transfer_tasks(cfg: ExperimentConfig) -> list:
    tasks = task_set(cfg.distribution, cfg.evaluation.split)
    return tasks[: cfg.transfer.max_tasks] if cfg.transfer.max_tasks else tasks


def run_seed(cfg: ExperimentConfig, task_index: int) -> int:
    return cfg.seed * 7919 + 31 * task_index


def curve_key(cfg: ExperimentConfig, method: str, task_index: int, policy_key: str | None) -> str:
    """What one curve reads: the task, its seed, the method's SAC settings (as make_agent builds
    them), the schedule, and for mbml_init the imitation settings and the policy."""
    t = cfg.transfer
    reads = {"distribution": cfg.distribution, "task": transfer_tasks(cfg)[task_index],
             "seed": run_seed(cfg, task_index), "method": method, "horizon": cfg.evaluation.horizon,
             "version": CURVE_VERSION,
             "env": to_dict(cfg.env),
             "sac": to_dict(method_sac_config(method, t, cfg.distill.q_hidden)),
             "env_steps": t.env_steps, "eval_every": t.eval_every, "eval_episodes": t.eval_episodes,
             "warmup_steps": t.warmup_steps}
    if method == "mbml_init":
        reads.update(imitation=[t.imitation_transitions, t.imitation_steps], policy=policy_key)
    else:
        reads["random_steps"] = t.random_steps
    return stable_hash(reads)


@contextmanager
def locked(path: Path):
    """An exclusive lock on `path`, waited for; released when the block ends or the process
    dies (flock: needs one file system for all the trials that share it)."""
    with _Locks() as locks:
        locks.take(path, block=True)
        yield


def run_transfer(cfg: ExperimentConfig, policy, table, ident: dict, address: str | None = None,
                 show: bool = True, store: str | Path | None = None, policy_key: str | None = None,
                 on_curve=None, settings: tuple = (), gpus: float | None = None) -> list[dict]:
    """Every transfer method on every test task; each finished curve is a part of `table` (a
    path or URI, or a ResultsWriter). `store`: the workspace whose artifact cache keeps curves
    (needs `policy_key`, the trained policy's key); `on_curve(rows so far, curves done, total)`
    after each curve. `gpus` per run: transfer.num_gpus by default (0 inside a Tune trial, whose
    reservation holds no GPU for its child tasks)."""
    ensure_ray(address)
    if gpus is None:
        gpus = gpu_request(cfg.transfer.num_gpus, cfg.device, "transfer.num_gpus")
    writer = table if isinstance(table, results.ResultsWriter) else None
    if writer is None:
        results.prepare(str(table))
        writer = results.ResultsWriter(str(table), ident["trial_id"],
                                       results.results_schema(settings), flush_units=1).start()
    cache = ArtifactStore(store) if store is not None else None
    jobs = [(i, task, method) for i, task in enumerate(transfer_tasks(cfg))
            for method in cfg.transfer.methods]
    keys = [curve_key(cfg, m, i, policy_key) if cache else None for i, _, m in jobs]
    ref = ray.put(policy)
    all_rows: list[dict] = []
    done = [0]

    def submit(j: int):
        i, task, method = jobs[j]
        return _transfer_remote.options(num_gpus=gpus).remote(
            ref if method == "mbml_init" else None, cfg.distribution, task, cfg.transfer,
            cfg.distill.q_hidden, method, run_seed(cfg, i), cfg.evaluation.horizon,
            to_dict(cfg.env), cfg.device if gpus else "cpu")

    def finish(j: int, curve: dict) -> str:
        i, task, method = jobs[j]
        if cache is not None and not cache.exists(CURVE, keys[j]):
            cache.save(CURVE, keys[j], curve, {"method": method, "task_index": i})
        rows = curve_rows(ident, i, task, cfg.evaluation.split, curve)
        writer.add(j, rows, final=True)
        all_rows.extend(rows)
        done[0] += 1
        if on_curve is not None:
            on_curve(all_rows, done[0], len(jobs))
        return (f"  transfer {method} on test task {i}: return {curve['returns'][0]:.1f} -> "
                f"{curve['returns'][-1]:.1f} after {curve['env_steps'][-1]} env steps")

    with _Locks() as locks:
        mine, waiting = [], []
        for j in range(len(jobs)):
            if cache is not None and cache.exists(CURVE, keys[j]):
                finish(j, cache.load(CURVE, keys[j])[0])
            elif cache is None or locks.take(cache.dir(CURVE, keys[j]) / ".lock", block=False):
                mine.append(j)
            else:
                waiting.append(j)  # another trial runs it: wait once ours are done
        refs = [submit(j) for j in mine]

        def on_result(key, curve):
            line = finish(key, curve)
            if cache is not None:
                locks.release(cache.dir(CURVE, keys[key]) / ".lock")
            return line

        wait_with_progress(refs, None, total=len(refs), desc=f"transfer {cfg.distribution}",
                           unit="run", on_result=on_result, keys=mine, show=show)
        for j in waiting:
            with locked(cache.dir(CURVE, keys[j]) / ".lock"):
                curve = (cache.load(CURVE, keys[j])[0] if cache.exists(CURVE, keys[j])
                         else ray.get(submit(j)))  # its runner died before finishing it
                finish(j, curve)
    writer.flush()
    return all_rows


class _Locks:
    """Non-blocking locks held until released or the block ends."""

    def __init__(self):
        self.held: dict[Path, int] = {}

    def __enter__(self):
        return self

    def take(self, path: Path, block: bool = False) -> bool:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if block else fcntl.LOCK_NB))
        except BlockingIOError:
            os.close(fd)
            return False
        self.held[path] = fd
        return True

    def release(self, path: Path) -> None:
        fd = self.held.pop(path, None)
        if fd is not None:
            os.close(fd)

    def __exit__(self, *exc):
        for path in list(self.held):
            self.release(path)


def final_returns(rows: list[dict]) -> dict[str, float]:
    """Per transfer method: the mean over test tasks of the return at its last env step."""
    out = {}
    for method in sorted({r["method"] for r in rows}):
        mine = [r for r in rows if r["method"] == method]
        last = max(r["env_steps"] for r in mine)
        values = [r["return"] for r in mine if r["env_steps"] == last]
        out[method] = sum(values) / len(values)
    return out


def curve_rows(ident: dict, task_index: int, task, split: str, curve: dict) -> list[dict]:
    return [{**ident, "kind": "transfer", "method": curve["method"], "env_steps": step,
             "wall_s": wall, "split": split, "task_index": task_index, "task": json.dumps(task),
             "return": ret}
            for step, ret, wall in zip(curve["env_steps"], curve["returns"], curve["wall_s"])]
