"""Stage 1: per training task, a BCQ teacher, a reward ensemble and (where dynamics differ) a
next-state ensemble, one Ray remote task per training task.

Each component is an artifact keyed by (task batch fingerprint, its own config, seed): a second
run with the same inputs trains nothing, a changed config retrains only that component, and a
restarted task continues from the checkpoint its component wrote last.

With `teachers.tasks_per_worker` > 1 the BCQ teachers of a fixed group of tasks (0..n-1,
n..2n-1, ...) are one batched model sharing one random stream, so a teacher depends on its whole
group: the group is part of its key, and a missing teacher is made by training its whole group
again (never alone, which would store a different model under the same key). Unset, the group
is every task where the Ray tasks get a GPU and one task otherwise (`group_size`).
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
from mtbrl.config import EnvConfig, ExperimentConfig, TeachersConfig, key_dict, to_dict
from mtbrl.data import MultiTaskBatch, TaskBatch, read_metadata
from mtbrl.envs import get_distribution, make_env
from mtbrl.pipeline.artifacts import ArtifactStore, artifact_key, load_torch, save_torch
from mtbrl.pipeline.collect import task_file, task_groups, task_seed, train_tasks
from mtbrl.pipeline.progress import ProgressBoard, Reporter, wait_with_progress
from mtbrl.pipeline.runtime import (ensure_ray, gpu_request, rng_state, seed_everything,
                                    set_rng_state, set_torch_threads, task_device)
from mtbrl.errors import ArtifactError, TrainingError

COMPONENTS = ("bcq", "reward_ensemble", "next_state_ensemble")


class BatchTrainer:
    """Adapts a (batched) agent with `update(batch)` to the resumable loop: member m samples
    mini-batches from task batch m only."""

    def __init__(self, agent, batches: MultiTaskBatch, batch_size: int):
        self.agent, self.batches, self.batch_size = agent, batches, batch_size

    @property
    def steps(self) -> int:
        return self.agent.steps

    def update(self, generator: torch.Generator) -> dict[str, float]:
        return self.agent.update(self.batches.sample(self.batch_size, generator))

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


def component_keys(cfg: TeachersConfig, fingerprint: str, seed: int, distribution: str,
                   group: list[tuple[str, int]] | None = None) -> dict:
    """One artifact key per component; the next-state ensemble only where dynamics differ.
    `group`: (fingerprint, seed) of every task whose BCQ teacher is trained in one batched model
    with this one (itself included); a group of one leaves the key as a lone teacher's."""
    keys = {name: artifact_key(component=name, data=fingerprint, seed=seed,
                               config=key_dict(getattr(cfg, name)))
            for name in COMPONENTS}
    if group is not None and len(group) > 1:
        keys["bcq"] = artifact_key(component="bcq", data=fingerprint, seed=seed,
                                   config=key_dict(cfg.bcq), batched_with=[list(g) for g in group])
    if get_distribution(distribution).differs_in != "dynamics":
        keys.pop("next_state_ensemble")
    return keys


def group_keys(cfg: TeachersConfig, fingerprints: list[str], seeds: list[int],
               distribution: str) -> list[dict]:
    """The component keys of every task of one batched group, in order."""
    group = list(zip(fingerprints, seeds))
    return [component_keys(cfg, fp, seed, distribution, group) for fp, seed in group]


def group_size(cfg: TeachersConfig, n_tasks: int, gpus: float) -> int:
    """How many teachers one Ray task trains as one batched model: `tasks_per_worker`, or by
    default all of them where the Ray tasks get a GPU (`gpus` > 0: one kernel for K tasks, not K
    processes sharing the device) and one per Ray task on CPUs (two processes beat one 2-thread
    process there)."""
    if cfg.tasks_per_worker is not None:
        return max(1, cfg.tasks_per_worker)
    return max(1, n_tasks) if gpus > 0 else 1


def teacher_groups(cfg: ExperimentConfig, gpus: float = 0.0) -> list[list[int]]:
    """The fixed groups of training tasks whose BCQ teachers are one batched model each, of
    `group_size` tasks given the GPUs a stage-1 Ray task gets (`gpus`, from `gpu_request`)."""
    n_tasks = len(train_tasks(cfg))
    return task_groups(n_tasks, group_size(cfg.teachers, n_tasks, gpus))


def teacher_keys(cfg: ExperimentConfig, data_dir: str | Path, gpus: float = 0.0) -> list[dict]:
    """The component keys of every training task of `cfg`, collected into `data_dir`; `gpus` as
    `teacher_groups` (it decides the default groups, which are part of the BCQ keys)."""
    keys: list[dict] = []
    for group in teacher_groups(cfg, gpus):
        keys += group_keys(cfg.teachers,
                           [read_metadata(task_file(data_dir, i))["content_sha256"] for i in group],
                           [task_seed(cfg.data_seed, i) for i in group], cfg.distribution)
    return keys


def own_task_seed(task_seed: int) -> int:
    """The episodes' seed of a teacher's score on its own task (`--evaluate`): its task seed +
    20,000, apart from the SAC's final episode (+10,000) and the data's own episodes."""
    return task_seed + 20_000


def evaluate_bcq(agent: BCQ, distribution: str, task, episodes: int, horizon: int | None,
                 seed: int, env_cfg: EnvConfig = EnvConfig()) -> float:
    """The mean return of `agent` on `task`; the RNG streams of the caller are left as they were
    (a selection during training must not reseed the training's noise)."""
    env = make_env(distribution, task=task, horizon=horizon, **to_dict(env_cfg))
    with torch.random.fork_rng(devices=[]):  # the CPU stream only: a GPU's is never touched
        torch.default_generator.manual_seed(seed)  # the candidates' noise: same model, same return
        returns = rollout(env, agent.act, episodes, seed=seed)
    return sum(returns) / len(returns)


def train_task_teachers(distribution: str, task_index: int, task, data_path: str | Path,
                        cfg: TeachersConfig, seed: int, root: str | Path, evaluate: bool = False,
                        horizon: int | None = None, report=None, env_cfg: EnvConfig = EnvConfig(),
                        device: torch.device | str = "cpu") -> dict:
    """Train (or find) every component of one task; returns keys, what was trained, timings."""
    return train_teachers(distribution, [task_index], [task], [data_path], cfg, [seed], root,
                          evaluate, horizon, report, env_cfg, device)[0]


def train_teachers(distribution: str, task_indices: list[int], tasks: list,
                   data_paths: list[str | Path], cfg: TeachersConfig, seeds: list[int],
                   root: str | Path, evaluate: bool = False, horizon: int | None = None,
                   report=None, env_cfg: EnvConfig = EnvConfig(),
                   device: torch.device | str = "cpu") -> list[dict]:
    """Every component of each task, trained on `device`: the BCQ teachers of the group trained
    together as one batched model (all of them when one is missing: see the module's docstring),
    the ensembles one task after the other. The artifacts are the same whatever the device
    (loaded onto the CPU, then moved where they are used)."""
    store = ArtifactStore(root)
    spec = get_distribution(distribution)
    batches = [TaskBatch.load(p, distribution) for p in data_paths]
    keys = group_keys(cfg, [b.fingerprint for b in batches], seeds, distribution)
    summaries = [{"task_index": i, "keys": k, "trained": [], "cached": [], "resumed_from_step": {},
                  "wall_s": {}} for i, k in zip(task_indices, keys)]
    progress = _Progress(report)
    absent = [m for m, k in enumerate(keys) if not store.exists("bcq", k["bcq"])]
    missing = list(range(len(keys))) if absent else []  # the whole group, or nothing
    for m, k in enumerate(keys):
        if m not in absent:
            summaries[m]["cached"].append("bcq")
            summaries[m]["wall_s"]["bcq"] = store.meta("bcq", k["bcq"]).get("wall_s", 0.0)
    if missing:
        start = time.time()
        seed_everything(seeds[missing[0]])
        generator = torch.Generator().manual_seed(seeds[missing[0]])
        agent = BCQ(spec.obs_dim, spec.act_dim, spec.max_action, cfg.bcq, members=len(missing),
                    device=device)
        trainer = BatchTrainer(agent, MultiTaskBatch([batches[m] for m in missing], device),
                               cfg.bcq.batch_size)
        on_step = _best_by_return(agent, cfg, distribution, [tasks[m] for m in missing], horizon,
                                  seeds[missing[0]], env_cfg) if cfg.bcq.select_best_by_online_return else None
        group_key = artifact_key(component="bcq_group", members=[keys[m]["bcq"] for m in missing])
        result = run_resumable(trainer, cfg.bcq.steps, store.checkpoint("bcq_group", group_key),
                               cfg.checkpoint_every, generator,
                               progress.stage(len(missing)), on_step)
        wall = (time.time() - start) / len(missing)
        for j, m in enumerate(missing):
            if m not in absent:  # the same model as the stored one: keep that
                continue
            best = result["extra"].get("best_state", {}).get(j)
            _save(store, "bcq", keys[m]["bcq"], best or agent.member_state(j), cfg, distribution,
                  task_indices[m], tasks[m], seeds[m], batches[m], result, wall,
                  best_return=result["extra"].get("best_return", {}).get(j),
                  batched_with=[task_indices[i] for i in missing])
            _done(summaries[m], "bcq", result, wall)
        store.checkpoint("bcq_group", group_key).unlink(missing_ok=True)
    for m, k in enumerate(keys):
        for name in (n for n in ("reward_ensemble", "next_state_ensemble") if n in k):
            if store.exists(name, k[name]):
                summaries[m]["cached"].append(name)
                summaries[m]["wall_s"][name] = store.meta(name, k[name]).get("wall_s", 0.0)
                continue
            start = time.time()
            seed_everything(seeds[m])
            generator = torch.Generator().manual_seed(seeds[m])
            target = "reward" if name == "reward_ensemble" else "next_state"
            model = PredictionEnsemble(spec.obs_dim, spec.act_dim, target, getattr(cfg, name), device)
            result = run_resumable(EnsembleTrainer(model, batches[m]), getattr(cfg, name).steps,
                                   store.checkpoint(name, k[name]), cfg.checkpoint_every, generator,
                                   progress.stage(1))
            wall = time.time() - start
            _save(store, name, k[name], model.state_dict(), cfg, distribution, task_indices[m],
                  tasks[m], seeds[m], batches[m], result, wall)
            _done(summaries[m], name, result, wall)
    progress.finish()
    if evaluate:
        for m, k in enumerate(keys):
            agent = BCQ(spec.obs_dim, spec.act_dim, spec.max_action, cfg.bcq)
            agent.load_state_dict(store.load("bcq", k["bcq"])[0])
            summaries[m]["bcq_return"] = evaluate_bcq(agent, distribution, tasks[m],
                                                      cfg.bcq.eval_episodes, horizon, own_task_seed(seeds[m]),
                                                      env_cfg)
    return summaries


class _Progress:
    """Sums the steps of the successive trainings of one Ray task into one counter."""

    def __init__(self, report):
        self.report, self.base, self.last = report, 0, 0

    def stage(self, weight: int):
        self.base += self.last
        self.last = 0

        def push(step: int) -> None:
            self.last = step * weight
            if self.report is not None:
                self.report(self.base + self.last)

        return push

    def finish(self) -> None:
        if self.report is not None:
            self.report(self.base + self.last, force=True)


def _save(store, name, key, state, cfg, distribution, task_index, task, seed, batch, result, wall,
          **extra) -> None:
    store.save(name, key, state, {
        "distribution": distribution, "task_index": task_index, "task": task, "seed": seed,
        "data_fingerprint": batch.fingerprint, "config": to_dict(getattr(cfg, name)),
        "steps": getattr(cfg, name).steps, "history": result["history"], "wall_s": wall,
        "resumed_from_step": result["resumed_from_step"], **extra})


def _done(summary: dict, name: str, result: dict, wall: float) -> None:
    summary["trained"].append(name)
    summary["resumed_from_step"][name] = result["resumed_from_step"]
    summary["wall_s"][name] = wall


def _best_by_return(agent: BCQ, cfg: TeachersConfig, distribution, tasks, horizon, seed, env_cfg):
    """USES THE ENVIRONMENT during batch training (the official code's model selection):
    keeps, per member, the state with the best online return on its own task. The evaluations
    draw from none of the training's random streams, so the states evaluated are those a run
    without the selection passes through."""

    def on_step(step: int, extra: dict) -> None:
        if step % cfg.bcq.eval_every and step != cfg.bcq.steps:
            return
        best_return, best_state = extra.setdefault("best_return", {}), extra.setdefault("best_state", {})
        with torch.random.fork_rng(devices=[]):  # building `lone` draws weights: not training's stream
            lone = BCQ(agent.actor.net.layers[0].weight.shape[1] - agent.act_dim, agent.act_dim,
                       agent.actor.max_action, cfg.bcq)
        for j, task in enumerate(tasks):
            lone.load_state_dict(agent.member_state(j))
            ret = evaluate_bcq(lone, distribution, task, cfg.bcq.eval_episodes, horizon, seed, env_cfg)
            if ret > best_return.get(j, float("-inf")):
                best_return[j], best_state[j] = ret, copy.deepcopy(agent.member_state(j))

    return on_step


@ray.remote(num_cpus=1)
def _teachers_remote(distribution, task_indices, *args, board=None, device="auto", **kwargs):
    set_torch_threads()
    return train_teachers(distribution, task_indices, *args,
                          report=Reporter(board, tuple(task_indices)),
                          device=task_device(device), **kwargs)


def run_teachers(cfg: ExperimentConfig, data_dir: str | Path, root: str | Path,
                 evaluate: bool = False, address: str | None = None, show: bool = True,
                 make: bool = True) -> list[dict]:
    """Stage 1 for every training task of `cfg`, one Ray task each; cached components are reused
    (`make` False: only those, ArtifactError naming the tasks missing one)."""
    ensure_ray(address)
    tasks = train_tasks(cfg)
    teachers = cfg.teachers
    per_task = teachers.bcq.steps + teachers.reward_ensemble.steps + (
        teachers.next_state_ensemble.steps
        if get_distribution(cfg.distribution).differs_in == "dynamics" else 0)
    store = ArtifactStore(root)
    # asked first: where the Ray tasks get a GPU, the default groups are larger (group_size)
    gpus = gpu_request(teachers.num_gpus, cfg.device, "teachers.num_gpus")
    all_keys = teacher_keys(cfg, data_dir, gpus)
    cached, groups = {}, []
    for group in teacher_groups(cfg, gpus):
        if evaluate or not all(store.exists(name, key) for i in group
                               for name, key in all_keys[i].items()):
            groups.append(group)
            continue
        for i in group:
            keys = all_keys[i]
            cached[i] = {"task_index": i, "keys": keys, "trained": [], "cached": list(keys),
                         "resumed_from_step": {},
                         "wall_s": {n: store.meta(n, k).get("wall_s", 0.0) for n, k in keys.items()}}
    todo = [i for group in groups for i in group]
    if todo and not make:
        raise ArtifactError(f"{Path(root) / 'artifacts'}: no stage-1 teachers of training tasks "
                            f"{todo} of {cfg.distribution} for these settings, and this caller "
                            "does not train them")
    board = ProgressBoard.remote() if todo else None
    refs = [_teachers_remote.options(num_gpus=gpus).remote(
                cfg.distribution, group, [tasks[i] for i in group],
                [str(task_file(data_dir, i)) for i in group], teachers,
                [task_seed(cfg.data_seed, i) for i in group], str(Path(root).absolute()),
                evaluate=evaluate, horizon=cfg.evaluation.horizon, env_cfg=cfg.env, board=board,
                device=cfg.device)
            for group in groups]

    def line(key, group):
        out = []
        for s in group:
            trained = ", ".join(s["trained"]) or "nothing (all cached)"
            ret = f"; BCQ return {s['bcq_return']:.1f}" if "bcq_return" in s else ""
            out.append(f"  task {s['task_index']}: trained {trained}{ret}")
        return "\n".join(out)

    done = wait_with_progress(refs, board, total=len(todo) * per_task,
                              desc=f"teachers {cfg.distribution}", unit="step", on_result=line,
                              keys=[tuple(g) for g in groups], show=show and bool(todo))
    by_task = {**cached, **{s["task_index"]: s for group in done for s in group}}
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

