"""Stage 0: one SAC run per training task, as Ray remote tasks, each written to its own Parquet file.

A rerun skips every task whose file is complete and valid and redoes the missing or broken ones;
each file is renamed into place only when its task finished, so a killed run loses only the
tasks in flight.
"""

from __future__ import annotations

import time
from pathlib import Path

import ray
import torch

from mtbrl.algos.online import ReplayBuffer, rollout, run_sac
from mtbrl.algos.sac import SAC
from mtbrl.config import CollectConfig, ExperimentConfig, stable_hash, to_dict
from mtbrl.data import is_valid_task_batch, read_metadata, write_task_batch
from mtbrl.envs import get_distribution, make_env, task_set
from mtbrl.pipeline.progress import ProgressBoard, Reporter, wait_with_progress
from mtbrl.pipeline.runtime import ensure_ray, seed_everything, set_torch_threads


def task_file(out_dir: str | Path, task_index: int) -> Path:
    return Path(out_dir) / f"task_{task_index:02d}.parquet"


def collect_task(distribution: str, task_index: int, task, cfg: CollectConfig, seed: int,
                 out_path: str | Path, split: str = "train", report=None) -> dict:
    """Run SAC on one task; keep the first `cfg.interactions` transitions of its buffer."""
    start = time.time()
    seed_everything(seed)
    spec = get_distribution(distribution)
    env = make_env(distribution, task=task, horizon=cfg.horizon)
    agent = SAC(spec.obs_dim, spec.act_dim, spec.max_action, cfg.sac)
    buffer = ReplayBuffer(cfg.sac_steps, spec.obs_dim, spec.act_dim)
    generator = torch.Generator().manual_seed(seed)

    def on_episode(log):
        if report is not None:
            report(buffer.size, f"task {task_index}: {log.returns[-1]:.0f}")

    log = run_sac(env, agent, buffer, cfg.sac_steps, cfg.random_steps, cfg.updates_per_step,
                  cfg.sac.batch_size, seed=seed, task_index=task_index, on_episode=on_episode,
                  generator=generator)
    final = rollout(env, lambda o: agent.act(o, deterministic=True), 1, seed=seed + 10_000)[0]
    kept = buffer.arrays(cfg.interactions)
    ends = [i for i, s in enumerate(log.end_steps) if s <= cfg.interactions]
    meta = {
        "distribution": distribution, "task_index": task_index, "task": task, "split": split,
        "seed": seed, "collector": {"algorithm": "sac", **to_dict(cfg)},
        "episode_returns": [log.returns[i] for i in ends],
        "episode_info_means": [log.info_means[i] for i in ends],
        "sac_return_curve": {"env_steps": log.end_steps, "returns": log.returns},
        "final_return": final, "wall_s": time.time() - start,
    }
    if report is not None:
        report(cfg.sac_steps, f"task {task_index}: final {final:.0f}", force=True)
    return write_task_batch(out_path, kept, meta)


@ray.remote(num_cpus=1)
def _collect_remote(distribution, task_index, task, cfg, seed, out_path, board):
    set_torch_threads()
    import mtbrl.envs  # noqa: F401  (registers the environments in this worker)

    meta = collect_task(distribution, task_index, task, cfg, seed, out_path,
                        report=Reporter(board, task_index))
    return {k: meta[k] for k in ("task_index", "final_return", "episode_returns", "wall_s",
                                 "n_transitions")}


def task_seed(data_seed: int, task_index: int) -> int:
    return 1000 * data_seed + task_index


def collection_dir(root: str | Path, cfg: ExperimentConfig) -> Path:
    """Content-addressed: one folder per (distribution, data seed, tasks, collector config)."""
    tasks = train_tasks(cfg)
    key = {"collect": to_dict(cfg.collect), "data_seed": cfg.data_seed, "tasks": tasks}
    return Path(root) / "data" / f"{cfg.distribution}-{stable_hash(key)}"


def train_tasks(cfg: ExperimentConfig) -> list:
    tasks = task_set(cfg.distribution, "train")
    return tasks[: cfg.n_train_tasks] if cfg.n_train_tasks else tasks


def run_collection(cfg: ExperimentConfig, out_dir: str | Path, address: str | None = None,
                   show: bool = True) -> list[dict]:
    """Collect every training task of `cfg` into `out_dir`, reusing valid files already there."""
    ensure_ray(address)
    out_dir = Path(out_dir)
    tasks = train_tasks(cfg)
    summaries: dict[int, dict] = {}
    todo = []
    for i, task in enumerate(tasks):
        path = task_file(out_dir, i)
        if is_valid_task_batch(path, cfg.distribution):
            meta = read_metadata(path)
            summaries[i] = {"task_index": i, "final_return": meta.get("final_return"),
                            "episode_returns": meta.get("episode_returns", []),
                            "wall_s": meta.get("wall_s", 0.0), "n_transitions": meta["n_transitions"],
                            "skipped": True}
        else:
            todo.append(i)
    if todo:
        board = ProgressBoard.remote()
        refs = [_collect_remote.remote(cfg.distribution, i, tasks[i], cfg.collect,
                                       task_seed(cfg.data_seed, i), str(task_file(out_dir, i)), board)
                for i in todo]

        def line(key, result):
            returns = result["episode_returns"]
            first = f"{returns[0]:.0f}" if returns else "n/a"
            return (f"  task {key}: final return {result['final_return']:.1f} "
                    f"(first episode {first}, {len(returns)} episodes, {result['wall_s']:.0f} s)")

        results = wait_with_progress(refs, board, total=len(todo) * cfg.collect.sac_steps,
                                     desc=f"collect {cfg.distribution}", unit="step",
                                     on_result=line, keys=todo, show=show)
        summaries.update({r["task_index"]: r for r in results})
    ordered = [summaries[i] for i in range(len(tasks))]
    if show:
        finals = [s["final_return"] for s in ordered]
        print(f"collected {len(ordered)} tasks of {cfg.distribution} into {out_dir} "
              f"({len(todo)} new, {len(ordered) - len(todo)} reused); final SAC returns "
              f"mean {sum(finals) / len(finals):.1f}, min {min(finals):.1f}, max {max(finals):.1f}")
    return ordered

