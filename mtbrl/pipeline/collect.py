"""Stage 0: one SAC run per training task, as Ray remote tasks, each written to its own Parquet file.
The same collection runs on the test or OOD tasks with `split` (`mtbrl collect --split test`):
data the method never trains on, for diagnostics that need each unseen task's own batch (e.g.
`bench/test_task_z.py`: the student with z at the posterior of that batch), in a folder of its own
and with seeds of its own.

A rerun skips every task whose file is complete and valid and redoes the missing or broken ones;
each file is renamed into place only when its task finished, so a killed run loses only the
steps of the tasks in flight since their last checkpoint (below).

With `collect.tasks_per_worker` > 1 the tasks are trained in fixed groups (0..n-1, n..2n-1, ...)
as one batched SAC, whose result for a task depends on the whole group. So a file is valid only
if it was made in its own group, and a missing or broken file is made again by rerunning its
whole group: one content per folder and file name, however the run was interrupted.

Inside a Ray task the group is checkpointed every `collect.checkpoint_every` steps
(`collect_state.py`): a stopped run goes on from the last checkpoint and ends with the files an
uninterrupted run makes, bit for bit.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import ray
import torch

from mtbrl.algos.online import ReplayBuffer, rollout, run_sac
from mtbrl.algos.sac import SAC
from mtbrl.config import CollectConfig, EnvConfig, ExperimentConfig, stable_hash, to_dict
from mtbrl.data import read_metadata, write_task_batch
from mtbrl.data.io import task_batch_problem
from mtbrl.envs import action_metadata, get_distribution, make_env, task_set
from mtbrl.errors import ArtifactError, ConfigError, StorageError
from mtbrl.pipeline.collect_state import GroupCheckpoint, group_dir, remove_group_dir
from mtbrl.pipeline.progress import ProgressBoard, Reporter, wait_with_progress
from mtbrl.pipeline.runtime import (ensure_ray, gpu_request, seed_everything, set_torch_threads,
                                    task_device)


def task_file(out_dir: str | Path, task_index: int) -> Path:
    return Path(out_dir) / f"task_{task_index:02d}.parquet"


def collect_tasks(distribution: str, task_indices: list[int], tasks: list, cfg: CollectConfig,
                  seeds: list[int], out_paths: list[str | Path], split: str = "train",
                  report=None, env_cfg: EnvConfig = EnvConfig(),
                  device: torch.device | str = "cpu") -> list[dict]:
    """Run SAC on each task (as one batched agent when several, on `device`); keep the first
    `cfg.interactions` transitions of each task's buffer and write one file per task.
    Actions are stored as the learners see them, normalised to [-1, 1] (metadata `actions`).
    With `cfg.checkpoint_every` the group is checkpointed beside the files and resumed from
    there (`collect_state.py`)."""
    start = time.time()
    seed_everything(seeds[0])
    spec = get_distribution(distribution)
    envs = [make_env(distribution, task=task, horizon=cfg.horizon, **to_dict(env_cfg)) for task in tasks]
    members = len(tasks)
    agent = SAC(spec.obs_dim, spec.act_dim, spec.max_action, cfg.sac, members=members, device=device)
    buffers = [ReplayBuffer(cfg.sac_steps, spec.obs_dim, spec.act_dim) for _ in tasks]
    generator = torch.Generator().manual_seed(seeds[0])
    checkpoint = GroupCheckpoint(group_dir(Path(out_paths[0]).parent, task_indices), {
        "distribution": distribution, "tasks": tasks, "task_indices": task_indices, "seeds": seeds,
        "collect": collector_settings(cfg), "env": to_dict(env_cfg), "split": split,
        "device": torch.device(device).type, "threads": torch.get_num_threads()})
    restored = checkpoint.restore(agent, buffers, envs) if cfg.checkpoint_every else None
    spent = restored["elapsed_s"] if restored else 0.0
    if restored and report is not None:
        report(checkpoint.rows * members, f"tasks {task_indices}: resumed at step {checkpoint.rows}",
               force=True)

    def on_episode(m, log):
        if report is not None:
            report(buffers[m].size * members, f"task {task_indices[m]}: {log.returns[-1]:.0f}")

    def on_checkpoint(loop):
        try:
            checkpoint.save(agent, buffers, loop, spent + time.time() - start)
        except StorageError as exc:  # a full disk costs the checkpoint, not the collection
            print(f"{exc}; tasks {task_indices} go on without this checkpoint", flush=True)

    logs = run_sac(envs, agent, buffers, cfg.sac_steps, cfg.random_steps, cfg.updates_per_step,
                   cfg.sac.batch_size, seeds=seeds, task_indices=task_indices,
                   on_episode=on_episode, generator=generator,
                   checkpoint_every=cfg.checkpoint_every, on_checkpoint=on_checkpoint,
                   resume=restored["loop"] if restored else None)
    wall = (spent + time.time() - start) / members
    metas = []
    for m, (i, task, log, path) in enumerate(zip(task_indices, tasks, logs, out_paths)):
        def policy(o, m=m):
            return agent.act(np.repeat(np.asarray(o)[None], members, 0), deterministic=True)[m]

        final = rollout(envs[m], policy, 1, seed=seeds[m] + 10_000)[0]
        ends = [e for e, s in enumerate(log.end_steps) if s <= cfg.interactions]
        meta = {
            "distribution": distribution, "task_index": i, "task": task, "split": split,
            "seed": seeds[m], "collector": {"algorithm": "sac", "batched_with": task_indices,
                                            **collector_settings(cfg)},
            "env": to_dict(env_cfg), "actions": action_metadata(distribution),
            "episode_returns": [log.returns[e] for e in ends],
            "episode_info_means": [log.info_means[e] for e in ends],
            "sac_return_curve": {"env_steps": log.end_steps, "returns": log.returns},
            "final_return": final, "wall_s": wall,
        }
        metas.append(write_task_batch(path, buffers[m].arrays(cfg.interactions), meta))
    checkpoint.clear()
    if report is not None:
        report(cfg.sac_steps * members, f"tasks {task_indices}: done", force=True)
    return metas


@ray.remote(num_cpus=1)
def _collect_remote(distribution, task_indices, tasks, cfg, seeds, out_paths, board, env_cfg, device,
                    split):
    set_torch_threads()
    import mtbrl.envs  # noqa: F401  (registers the environments in this worker)

    metas = collect_tasks(distribution, task_indices, tasks, cfg, seeds, out_paths, split=split,
                          report=Reporter(board, tuple(task_indices)), env_cfg=env_cfg,
                          device=task_device(device))
    return [{k: meta[k] for k in ("task_index", "final_return", "episode_returns", "wall_s",
                                  "n_transitions")} for meta in metas]


# `collect` settings that say where or how safely the work runs, not what it makes: out of the
# folder's key and the files' metadata.
NOT_CONTENT = ("num_gpus", "checkpoint_every")


def collector_settings(cfg: CollectConfig) -> dict:
    """The collector settings that decide what a collection makes (the folder's key, each file's
    metadata): all of `collect` but `NOT_CONTENT`."""
    return {k: v for k, v in to_dict(cfg).items() if k not in NOT_CONTENT}


# where each split's seeds start inside a data seed's block of 1000 (training task i: + i), so
# that no test or OOD task replays a training task's random actions and initial weights
SPLIT_SEED_OFFSET = {"train": 0, "test": 500, "ood": 700}


def task_seed(data_seed: int, task_index: int, split: str = "train") -> int:
    return 1000 * data_seed + SPLIT_SEED_OFFSET[split] + task_index


def collection_dir(root: str | Path, cfg: ExperimentConfig, split: str = "train") -> Path:
    """Content-addressed: one folder per (distribution, data seed, tasks, collector and env config);
    the GPUs a task asks for say where it runs, not what it makes, and stay out of the key. The
    test and OOD tasks' folders are named with their split (the training folders' names, from
    before splits, are unchanged)."""
    tasks = split_tasks(cfg, split)
    key = {"collect": collector_settings(cfg.collect), "data_seed": cfg.data_seed, "tasks": tasks,
           "env": to_dict(cfg.env)}
    if split == "train":
        return Path(root) / "data" / f"{cfg.distribution}-{stable_hash(key)}"
    return Path(root) / "data" / f"{cfg.distribution}-{split}-{stable_hash({**key, 'split': split})}"


def train_tasks(cfg: ExperimentConfig) -> list:
    tasks = task_set(cfg.distribution, "train")
    return tasks[: cfg.n_train_tasks] if cfg.n_train_tasks is not None else tasks


def split_tasks(cfg: ExperimentConfig, split: str = "train") -> list:
    """The tasks a collection of `split` runs on: the config's training tasks, or the test or
    OOD tasks an evaluation of that split plays (the first `evaluation.max_tasks`, all when
    None; TaskError naming the splits the distribution has)."""
    if split not in SPLIT_SEED_OFFSET:
        raise ConfigError(f"split: expected one of {', '.join(SPLIT_SEED_OFFSET)}, got {split!r}")
    if split == "train":
        return train_tasks(cfg)
    return played_tasks(cfg.distribution, split, cfg.evaluation.max_tasks)


def played_tasks(distribution: str, split: str, max_tasks: int | None) -> list:
    """The tasks an evaluation of `split` plays: the split's first `max_tasks` (all when None);
    the one definition shared by the evaluations and the collections of that split."""
    tasks = task_set(distribution, split)
    return tasks[:max_tasks] if max_tasks else tasks


def task_groups(n_tasks: int, tasks_per_worker: int) -> list[list[int]]:
    """The fixed groups of task indices trained together as one batched SAC."""
    size = max(1, tasks_per_worker)
    return [list(range(g, min(g + size, n_tasks))) for g in range(0, n_tasks, size)]


def file_problem(cfg: ExperimentConfig, out_dir: str | Path, index: int, task,
                 group: list[int], split: str = "train") -> str | None:
    """Why `task_file(out_dir, index)` is not task `index`'s batch of this collection (one line),
    or None: it must read, be that task's, and, when the collector made it, come from the same
    collector settings, seed and group."""
    path = task_file(out_dir, index)
    problem = task_batch_problem(path, cfg.distribution, index, task)
    if problem is not None:
        return problem
    meta = read_metadata(path)
    collector = meta.get("collector")
    if collector is None or meta.get("source"):  # imported (Minari) on purpose: task checked
        return None
    made = {k: v for k, v in collector.items() if k not in ("algorithm", "batched_with", *NOT_CONTENT)}
    if meta.get("split", "train") != split:
        return f"{path}: a batch of a {meta.get('split')} task, not of the {split} tasks"
    seed = task_seed(cfg.data_seed, index, split)
    if made != collector_settings(cfg.collect) or meta.get("seed") != seed:
        return f"{path}: collected with other settings or another seed than this folder's"
    if list(collector.get("batched_with") or [index]) != group:
        return (f"{path}: collected in the group of tasks {collector.get('batched_with')}, "
                f"not {group} (a batched SAC's result depends on its whole group)")
    return None


def run_collection(cfg: ExperimentConfig, out_dir: str | Path, address: str | None = None,
                   show: bool = True, make: bool = True, split: str = "train") -> list[dict]:
    """Collect every training task of `cfg` (or every task of `split`) into `out_dir`, reusing
    valid files already there (`make` False: only those, ArtifactError naming the tasks without
    one)."""
    tasks = split_tasks(cfg, split)
    ensure_ray(address)
    out_dir = Path(out_dir)
    summaries: dict[int, dict] = {}
    groups, replaced = [], []
    for group in task_groups(len(tasks), cfg.collect.tasks_per_worker):
        found = {i: file_problem(cfg, out_dir, i, tasks[i], group, split) for i in group}
        if any(found.values()):
            groups.append(group)
            again = f" (its group of tasks {group} is collected again)" if len(group) > 1 else ""
            replaced += [f"replacing {p}{again}" for i, p in found.items()
                         if p and task_file(out_dir, i).exists()]
            continue
        remove_group_dir(group_dir(out_dir, group))  # left by a stop after its files were written
        for i in group:
            meta = read_metadata(task_file(out_dir, i))
            summaries[i] = {"task_index": i, "final_return": meta.get("final_return"),
                            "episode_returns": meta.get("episode_returns", []),
                            "wall_s": meta.get("wall_s", 0.0), "n_transitions": meta["n_transitions"],
                            "skipped": True}
    todo = [i for group in groups for i in group]
    if todo and not make:
        which = "training" if split == "train" else split
        raise ArtifactError(f"{out_dir}: no valid stage-0 data for {which} tasks {todo} of "
                            f"{cfg.distribution}, and this caller does not make it")
    if show and replaced:
        print("\n".join(replaced), flush=True)
    if todo:
        board = ProgressBoard.remote()
        gpus = gpu_request(cfg.collect.num_gpus, cfg.device, "collect.num_gpus")
        refs = [_collect_remote.options(num_gpus=gpus).remote(
                    cfg.distribution, group, [tasks[i] for i in group], cfg.collect,
                    [task_seed(cfg.data_seed, i, split) for i in group],
                    [str(task_file(out_dir, i)) for i in group], board, cfg.env, cfg.device, split)
                for group in groups]

        def line(key, results):
            lines = []
            for r in results:
                returns = r["episode_returns"]
                first = f"{returns[0]:.0f}" if returns else "n/a"
                lines.append(f"  task {r['task_index']}: final return {r['final_return']:.1f} "
                             f"(first episode {first}, {len(returns)} episodes)")
            return "\n".join(lines)

        results = wait_with_progress(refs, board, total=len(todo) * cfg.collect.sac_steps,
                                     desc=f"collect {cfg.distribution}", unit="step",
                                     on_result=line, keys=[tuple(g) for g in groups], show=show)
        summaries.update({r["task_index"]: r for group in results for r in group})
    ordered = [summaries[i] for i in range(len(tasks))]
    if show:
        finals = [s["final_return"] for s in ordered]
        what = "" if split == "train" else f"{split} "
        print(f"collected {len(ordered)} {what}tasks of {cfg.distribution} into {out_dir} "
              f"({len(todo)} new, {len(ordered) - len(todo)} reused); final SAC returns "
              f"mean {sum(finals) / len(finals):.1f}, min {min(finals):.1f}, max {max(finals):.1f}")
    return ordered

