"""Stage 1: per training task, a BCQ teacher, a reward ensemble and (where dynamics differ) a
next-state ensemble, one Ray remote task per training task.

Each component is an artifact keyed by (task batch fingerprint, its own config, seed): a second
run with the same inputs trains nothing, a changed config retrains only that component, and a
restarted task continues from the checkpoint its component wrote last.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import ray
import torch

from mtbrl.algos.bcq import BCQ
from mtbrl.algos.ensembles import EnsembleTrainer, PredictionEnsemble
from mtbrl.algos.online import rollout
from mtbrl.config import ExperimentConfig, TeachersConfig, to_dict
from mtbrl.data import TaskBatch, read_metadata
from mtbrl.envs import get_distribution, make_env
from mtbrl.pipeline.artifacts import ArtifactStore, artifact_key, load_torch, save_torch
from mtbrl.pipeline.collect import task_file, task_seed, train_tasks
from mtbrl.pipeline.progress import ProgressBoard, Reporter, wait_with_progress
from mtbrl.pipeline.runtime import (ensure_ray, rng_state, seed_everything, set_rng_state,
                                    set_torch_threads)
from mtbrl.errors import TrainingError

COMPONENTS = ("bcq", "reward_ensemble", "next_state_ensemble")


class BatchTrainer:
    """Adapts an agent with `update(batch)` to the resumable loop: samples its own mini-batches."""

    def __init__(self, agent, batch: TaskBatch, batch_size: int):
        self.agent, self.batch, self.batch_size = agent, batch, batch_size

    @property
    def steps(self) -> int:
        return self.agent.steps

    def update(self, generator: torch.Generator) -> dict[str, float]:
        return self.agent.update(self.batch.sample(self.batch_size, generator))

    def state_dict(self) -> dict:
        return self.agent.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.agent.load_state_dict(state)


def run_resumable(trainer, total: int, checkpoint: Path, every: int, generator: torch.Generator,
                  report=None, on_step=None, log_every: int = 50) -> dict:
    """Train to `total` steps, checkpointing everything (trainer, generator, RNGs, history)."""
    extra, history, resumed = {}, [], 0
    if checkpoint.exists():
        state = load_torch(checkpoint)
        trainer.load_state_dict(state["trainer"])
        generator.set_state(state["generator"])
        set_rng_state(state["rng"])
        history, extra, resumed = state["history"], state["extra"], trainer.steps
    while trainer.steps < total:
        metrics = trainer.update(generator)
        step = trainer.steps
        if any(v != v for v in metrics.values()):  # NaN
            raise TrainingError(f"NaN loss at step {step}: {metrics}")
        if step % log_every == 0 or step == total:
            history.append({"step": step, **metrics})
        if on_step is not None:
            on_step(step, extra)
        if step % every == 0 and step < total:
            save_torch(checkpoint, {"trainer": trainer.state_dict(), "generator": generator.get_state(),
                                    "rng": rng_state(), "history": history, "extra": extra})
        if report is not None:
            report(step)
    return {"resumed_from_step": resumed, "history": history, "extra": extra}


def component_keys(cfg: TeachersConfig, fingerprint: str, seed: int, distribution: str) -> dict:
    """One artifact key per component; the next-state ensemble only where dynamics differ."""
    keys = {name: artifact_key(component=name, data=fingerprint, seed=seed,
                               config=to_dict(getattr(cfg, name)))
            for name in COMPONENTS}
    if get_distribution(distribution).differs_in != "dynamics":
        keys.pop("next_state_ensemble")
    return keys


def evaluate_bcq(agent: BCQ, distribution: str, task, episodes: int, horizon: int | None,
                 seed: int) -> float:
    env = make_env(distribution, task=task, horizon=horizon)
    torch.manual_seed(seed)  # the candidates' noise: the same model gives the same return
    returns = rollout(env, agent.act, episodes, seed=seed)
    return sum(returns) / len(returns)


def train_task_teachers(distribution: str, task_index: int, task, data_path: str | Path,
                        cfg: TeachersConfig, seed: int, root: str | Path, evaluate: bool = False,
                        horizon: int | None = None, report=None) -> dict:
    """Train (or find) every component of one task; returns keys, what was trained, timings."""
    store = ArtifactStore(root)
    batch = TaskBatch.load(data_path, distribution)
    spec = get_distribution(distribution)
    keys = component_keys(cfg, batch.fingerprint, seed, distribution)
    summary = {"task_index": task_index, "keys": keys, "trained": [], "cached": [],
               "resumed_from_step": {}, "wall_s": {}}
    steps_of = {"bcq": cfg.bcq.steps, "reward_ensemble": cfg.reward_ensemble.steps,
                "next_state_ensemble": cfg.next_state_ensemble.steps}
    done_before = 0
    for name, key in keys.items():
        if store.exists(name, key):
            summary["cached"].append(name)
            summary["wall_s"][name] = store.meta(name, key).get("wall_s", 0.0)
            done_before += steps_of[name]
            continue
        start = time.time()
        seed_everything(seed)
        generator = torch.Generator().manual_seed(seed)
        progress = None if report is None else (lambda s, base=done_before: report(base + s))
        if name == "bcq":
            agent = BCQ(spec.obs_dim, spec.act_dim, spec.max_action, cfg.bcq)
            trainer = BatchTrainer(agent, batch, cfg.bcq.batch_size)
            on_step = _best_by_return(agent, cfg, distribution, task, horizon, seed) \
                if cfg.bcq.select_best_by_online_return else None
            result = run_resumable(trainer, cfg.bcq.steps, store.checkpoint(name, key),
                                   cfg.checkpoint_every, generator, progress, on_step)
            state = result["extra"].get("best_state") or agent.state_dict()
        else:
            target = "reward" if name == "reward_ensemble" else "next_state"
            model = PredictionEnsemble(spec.obs_dim, spec.act_dim, target, getattr(cfg, name))
            trainer = EnsembleTrainer(model, batch)
            result = run_resumable(trainer, steps_of[name], store.checkpoint(name, key),
                                   cfg.checkpoint_every, generator, progress)
            state = model.state_dict()
        wall = time.time() - start
        store.save(name, key, state, {
            "distribution": distribution, "task_index": task_index, "task": task, "seed": seed,
            "data_fingerprint": batch.fingerprint, "config": to_dict(getattr(cfg, name)),
            "steps": steps_of[name], "history": result["history"], "wall_s": wall,
            "resumed_from_step": result["resumed_from_step"],
            "best_online_return": result["extra"].get("best_return")})
        summary["trained"].append(name)
        summary["resumed_from_step"][name] = result["resumed_from_step"]
        summary["wall_s"][name] = wall
        done_before += steps_of[name]
    if report is not None:
        report(done_before, force=True)
    if evaluate:
        agent = BCQ(spec.obs_dim, spec.act_dim, spec.max_action, cfg.bcq)
        agent.load_state_dict(store.load("bcq", keys["bcq"])[0])
        summary["bcq_return"] = evaluate_bcq(agent, distribution, task, cfg.bcq.eval_episodes,
                                             horizon, seed + 20_000)
    return summary


def _best_by_return(agent: BCQ, cfg: TeachersConfig, distribution, task, horizon, seed):
    """USES THE ENVIRONMENT during batch training (the official code's model selection)."""

    def on_step(step: int, extra: dict) -> None:
        if step % cfg.bcq.eval_every == 0 or step == cfg.bcq.steps:
            ret = evaluate_bcq(agent, distribution, task, cfg.bcq.eval_episodes, horizon, seed)
            if ret > extra.get("best_return", float("-inf")):
                extra["best_return"], extra["best_state"] = ret, copy.deepcopy(agent.state_dict())

    return on_step


@ray.remote(num_cpus=1)
def _teachers_remote(*args, board=None, **kwargs):
    set_torch_threads()
    return train_task_teachers(*args, report=Reporter(board, args[1]), **kwargs)


def run_teachers(cfg: ExperimentConfig, data_dir: str | Path, root: str | Path,
                 evaluate: bool = False, address: str | None = None, show: bool = True) -> list[dict]:
    """Stage 1 for every training task of `cfg`, one Ray task each; cached components are reused."""
    ensure_ray(address)
    tasks = train_tasks(cfg)
    teachers = cfg.teachers
    per_task = teachers.bcq.steps + teachers.reward_ensemble.steps + (
        teachers.next_state_ensemble.steps
        if get_distribution(cfg.distribution).differs_in == "dynamics" else 0)
    store = ArtifactStore(root)
    cached, todo = {}, []
    for i, task in enumerate(tasks):
        keys = component_keys(teachers, read_metadata(task_file(data_dir, i))["content_sha256"],
                              task_seed(cfg.data_seed, i), cfg.distribution)
        if not evaluate and all(store.exists(name, key) for name, key in keys.items()):
            cached[i] = {"task_index": i, "keys": keys, "trained": [], "cached": list(keys),
                         "resumed_from_step": {},
                         "wall_s": {n: store.meta(n, k).get("wall_s", 0.0) for n, k in keys.items()}}
        else:
            todo.append(i)
    board = ProgressBoard.remote() if todo else None
    refs = [_teachers_remote.remote(cfg.distribution, i, tasks[i], str(task_file(data_dir, i)),
                                    teachers, task_seed(cfg.data_seed, i), str(Path(root).absolute()),
                                    evaluate=evaluate, horizon=cfg.evaluation.horizon, board=board)
            for i in todo]

    def line(key, s):
        trained = ", ".join(s["trained"]) or "nothing (all cached)"
        ret = f"; BCQ return {s['bcq_return']:.1f}" if "bcq_return" in s else ""
        return f"  task {key}: trained {trained}{ret}"

    done = wait_with_progress(refs, board, total=len(todo) * per_task,
                              desc=f"teachers {cfg.distribution}", unit="step", on_result=line,
                              keys=todo, show=show and bool(todo))
    by_task = {**cached, **dict(zip(todo, done))}
    results = [by_task[i] for i in range(len(tasks))]
    if show:
        trained = sum(len(s["trained"]) for s in results)
        cached = sum(len(s["cached"]) for s in results)
        extra = ""
        if evaluate:
            rets = [s["bcq_return"] for s in results]
            extra = "; BCQ returns " + ", ".join(f"{r:.1f}" for r in rets) + \
                f" (mean {sum(rets) / len(rets):.1f})"
        print(f"teachers for {len(results)} tasks of {cfg.distribution}: {trained} components "
              f"trained, {cached} found in the cache{extra}")
    return results

