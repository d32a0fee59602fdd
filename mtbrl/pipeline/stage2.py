"""Building a stage-2 method from the stage 0-1 artifacts, for the tasks one worker owns."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np
import ray
import torch

from mtbrl.algos.bcq import BCQ
from mtbrl.algos.contextual_bcq import ContextualBCQ
from mtbrl.algos.pearl import BatchPEARL
from mtbrl.algos.single_task import SingleTaskBCQ
from mtbrl.algos.distill import VARIANTS, MBMLDistill, TeacherStack
from mtbrl.algos.ensembles import PredictionEnsemble, Relabeller
from mtbrl.algos.evaluate import evaluate_task
from mtbrl.algos.policy import Students
from mtbrl.config import EvalConfig, ExperimentConfig, to_dict
from mtbrl.data import MultiTaskBatch, TaskBatch
from mtbrl.envs import get_distribution, make_env, task_set
from mtbrl.errors import ConfigError
from mtbrl.pipeline.artifacts import ArtifactStore
from mtbrl.pipeline.collect import task_file
from mtbrl.pipeline.runtime import set_torch_threads


def split_tasks(n_tasks: int, world_size: int, rank: int) -> list[int]:
    """Contiguous blocks, so gathering by rank keeps the global task order."""
    return [int(i) for i in np.array_split(np.arange(n_tasks), world_size)[rank]]


def load_bcq(store: ArtifactStore, key: str, cfg: ExperimentConfig) -> BCQ:
    spec = get_distribution(cfg.distribution)
    agent = BCQ(spec.obs_dim, spec.act_dim, spec.max_action, cfg.teachers.bcq)
    agent.load_state_dict(store.load("bcq", key)[0])
    return agent


def load_ensemble(store: ArtifactStore, kind: str, key: str, cfg: ExperimentConfig) -> PredictionEnsemble:
    spec = get_distribution(cfg.distribution)
    target = "reward" if kind == "reward_ensemble" else "next_state"
    model = PredictionEnsemble(spec.obs_dim, spec.act_dim, target, getattr(cfg.teachers, kind))
    model.load_state_dict(store.load(kind, key)[0])
    return model


def build_algorithm(cfg: ExperimentConfig, root: str | Path, data_dir: str | Path,
                    keys: list[dict], local: list[int], world_size: int = 1,
                    gather=None, grad_sync=None):
    """The stage-2 algorithm of `cfg.method` over the `local` tasks of len(keys) training tasks."""
    store = ArtifactStore(root)
    spec = get_distribution(cfg.distribution)
    batches = MultiTaskBatch([TaskBatch.load(task_file(data_dir, i), cfg.distribution) for i in local])
    common = {"local_tasks": local, "n_tasks": len(keys), "seed": cfg.seed,
              "world_size": world_size, "grad_sync": grad_sync}
    if gather is not None:
        common["gather"] = gather
    if cfg.method in VARIANTS:
        teachers = TeacherStack([load_bcq(store, keys[i]["bcq"], cfg) for i in local])
        relabeller = None
        if cfg.method in ("full", "no_triplet"):
            rewards = [load_ensemble(store, "reward_ensemble", keys[i]["reward_ensemble"], cfg)
                       for i in local]
            nexts = [load_ensemble(store, "next_state_ensemble", keys[i]["next_state_ensemble"], cfg)
                     for i in local] if spec.differs_in == "dynamics" else None
            relabeller = Relabeller(rewards, nexts)
        torch.manual_seed(cfg.seed)  # identical initial students on every worker
        students = Students(spec.obs_dim, spec.act_dim, spec.max_action, cfg.distill,
                            phi=cfg.teachers.bcq.phi)
        return MBMLDistill(students, teachers, batches, cfg.distill, cfg.method,
                           relabeller=relabeller, **common)
    if cfg.method == "contextual_bcq":
        return ContextualBCQ(spec.obs_dim, spec.act_dim, spec.max_action, cfg.teachers.bcq,
                             cfg.contextual_bcq, cfg.distill.latent_dim, cfg.distill.encoder_hidden,
                             batches, **common)
    if cfg.method == "pearl":
        return BatchPEARL(spec.obs_dim, spec.act_dim, spec.max_action, cfg.pearl,
                          cfg.distill.encoder_hidden, batches, lr=cfg.pearl.lr, **common)
    if cfg.method == "single_task_bcq":
        index = cfg.stage2.single_task_index
        if not 0 <= index < len(keys):
            raise ConfigError(f"stage2.single_task_index must be in 0..{len(keys) - 1}, got {index}")
        return SingleTaskBCQ(load_bcq(store, keys[index]["bcq"], cfg))
    raise ConfigError(f"unknown method {cfg.method!r}")


def evaluation_protocol(cfg: ExperimentConfig, epoch: int, epochs: int) -> EvalConfig | None:
    """When and how stage 2 evaluates after `epoch` (of `epochs`): the full protocol
    (cfg.evaluation) after the last epoch, the intermediate one (its `intermediate_*` settings:
    fewer episodes or test tasks) every stage2.eval_every epochs before it, else None."""
    ev = cfg.evaluation
    if epoch == epochs - 1:
        return ev
    if (epoch + 1) % cfg.stage2.eval_every:
        return None
    episodes = ev.intermediate_episodes or ev.episodes
    return dataclasses.replace(
        ev, episodes=episodes, report_from=ev.intermediate_report_from or min(ev.report_from, episodes),
        max_tasks=ev.intermediate_max_tasks or ev.max_tasks)


def evaluation_tasks(cfg: ExperimentConfig, protocol: EvalConfig | None = None) -> list:
    ev = protocol or cfg.evaluation
    tasks = task_set(cfg.distribution, ev.split)
    return tasks[: ev.max_tasks] if ev.max_tasks else tasks


@ray.remote(num_cpus=1)
def _evaluate_remote(policy, distribution, task, horizon, episodes, report_from, seed, env_options):
    set_torch_threads()
    import mtbrl.envs  # noqa: F401

    env = make_env(distribution, task=task, horizon=horizon, **env_options)
    return evaluate_task(policy, env, episodes, report_from, seed)


def evaluate_policy(policy, cfg: ExperimentConfig, seed: int, cpus: float | None = 1,
                    placement_group=None, protocol: EvalConfig | None = None) -> list:
    """Alg. 5 on every evaluation task, one Ray remote task of `cpus` CPUs per task (in
    `placement_group` when given: a Tune trial's reservation), or with cpus=None one after
    another in this process (where no CPU is reserved for child tasks); `protocol` (default
    cfg.evaluation) says how many episodes on how many tasks."""
    ev = protocol or cfg.evaluation
    tasks = evaluation_tasks(cfg, ev)
    env_options = to_dict(cfg.env)
    if cpus is None:
        import mtbrl.envs  # noqa: F401

        return [evaluate_task(copy.deepcopy(policy), make_env(cfg.distribution, task=task,
                                                              horizon=ev.horizon, **env_options),
                              ev.episodes, ev.report_from, seed + 1000 * i)
                for i, task in enumerate(tasks)]
    options = {"num_cpus": cpus}
    if placement_group is not None:
        from ray.util.scheduling_strategies import PlacementGroupSchedulingStrategy

        options["scheduling_strategy"] = PlacementGroupSchedulingStrategy(placement_group)
    ref = ray.put(copy.deepcopy(policy))
    return ray.get([_evaluate_remote.options(**options).remote(
                        ref, cfg.distribution, task, ev.horizon, ev.episodes, ev.report_from,
                        seed + 1000 * i, env_options)
                    for i, task in enumerate(tasks)])
