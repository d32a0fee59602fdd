"""Building a stage-2 method from the stage 0-1 artifacts, for the tasks one worker owns.

`build_algorithm` reads the registry `BUILDERS` (method name -> builder), which must name every
method of `mtbrl.methods.METHODS`; each builder gets the same `Stage2Inputs` and returns a
`Stage2Method` (algos/base.py) on the inputs' device.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import ray
import torch

from mtbrl.algos.base import DataParallel, Stage2Method
from mtbrl.algos.bcq import BCQ
from mtbrl.algos.contextual_bcq import ContextualBCQ
from mtbrl.algos.distill import MBMLDistill, TeacherStack
from mtbrl.algos.ensembles import PredictionEnsemble, Relabeller
from mtbrl.algos.evaluate import evaluate_task
from mtbrl.algos.pearl import BatchPEARL
from mtbrl.algos.policy import Students
from mtbrl.algos.single_task import SingleTaskBCQ
from mtbrl.config import EvalConfig, ExperimentConfig, to_dict
from mtbrl.data import MultiTaskBatch, TaskBatch
from mtbrl.envs import get_distribution, make_env
from mtbrl.errors import ConfigError
from mtbrl.methods import DISTILL_METHODS, METHODS, relabels
from mtbrl.nets import resolve_device
from mtbrl.pipeline.artifacts import ArtifactStore
from mtbrl.pipeline.collect import played_tasks, task_file
from mtbrl.pipeline.runtime import set_torch_threads


def split_tasks(n_tasks: int, world_size: int, rank: int) -> list[int]:
    """Contiguous blocks, so gathering by rank keeps the global task order."""
    return [int(i) for i in np.array_split(np.arange(n_tasks), world_size)[rank]]


def load_bcq(store: ArtifactStore, key: str, cfg: ExperimentConfig,
             device: torch.device | str = "cpu") -> BCQ:
    spec = get_distribution(cfg.distribution)
    agent = BCQ(spec.obs_dim, spec.act_dim, spec.max_action, cfg.teachers.bcq, device=device)
    agent.load_state_dict(store.load("bcq", key)[0])
    return agent


def load_ensemble(store: ArtifactStore, kind: str, key: str, cfg: ExperimentConfig,
                  device: torch.device | str = "cpu") -> PredictionEnsemble:
    spec = get_distribution(cfg.distribution)
    target = "reward" if kind == "reward_ensemble" else "next_state"
    model = PredictionEnsemble(spec.obs_dim, spec.act_dim, target, getattr(cfg.teachers, kind), device)
    model.load_state_dict(store.load(kind, key)[0])
    return model


@dataclass
class Stage2Inputs:
    """What every builder may use: the config, the artifacts of the training tasks (`keys`),
    this worker's share of the tasks (`parallel`) and the device everything is made on."""

    cfg: ExperimentConfig
    store: ArtifactStore
    data_dir: Path
    keys: list[dict]
    parallel: DataParallel
    device: torch.device

    @property
    def spec(self):
        return get_distribution(self.cfg.distribution)

    @cached_property
    def batches(self) -> MultiTaskBatch:
        """The local tasks' batches, on the device."""
        return MultiTaskBatch([TaskBatch.load(task_file(self.data_dir, i), self.cfg.distribution)
                               for i in self.parallel.local], self.device)

    def teacher(self, i: int) -> BCQ:
        return load_bcq(self.store, self.keys[i]["bcq"], self.cfg, self.device)

    def ensemble(self, kind: str, i: int) -> PredictionEnsemble:
        return load_ensemble(self.store, kind, self.keys[i][kind], self.cfg, self.device)


Builder = Callable[[Stage2Inputs], Stage2Method]
BUILDERS: dict[str, Builder] = {}


def builds(*methods: str) -> Callable[[Builder], Builder]:
    """Register a builder for `methods` (names of mtbrl.methods.METHODS)."""
    def register(fn: Builder) -> Builder:
        for method in methods:
            if method not in METHODS or method in BUILDERS:
                raise ValueError(f"{method!r}: not a method of mtbrl.methods, or built twice")
            BUILDERS[method] = fn
        return fn

    return register


@builds(*DISTILL_METHODS)
def _distill(x: Stage2Inputs) -> MBMLDistill:
    cfg, spec, local = x.cfg, x.spec, x.parallel.local
    teachers = TeacherStack([x.teacher(i) for i in local])
    relabeller = None
    if relabels(cfg.method):
        rewards = [x.ensemble("reward_ensemble", i) for i in local]
        nexts = [x.ensemble("next_state_ensemble", i) for i in local] \
            if spec.differs_in == "dynamics" else None
        relabeller = Relabeller(rewards, nexts)
    torch.manual_seed(cfg.seed)  # identical initial students on every worker
    students = Students(spec.obs_dim, spec.act_dim, spec.max_action, cfg.distill,
                        phi=cfg.teachers.bcq.phi, device=x.device)
    return MBMLDistill(students, teachers, x.batches, cfg.distill, cfg.method, cfg.seed,
                       relabeller=relabeller, parallel=x.parallel,
                       total_steps=cfg.stage2.epochs * cfg.stage2.steps_per_epoch)


@builds("contextual_bcq")
def _contextual_bcq(x: Stage2Inputs) -> ContextualBCQ:
    cfg, spec = x.cfg, x.spec
    return ContextualBCQ(spec.obs_dim, spec.act_dim, spec.max_action, cfg.teachers.bcq,
                         cfg.contextual_bcq, cfg.distill.latent_dim, cfg.distill.encoder_hidden,
                         x.batches, cfg.seed, parallel=x.parallel, device=x.device)


@builds("pearl")
def _pearl(x: Stage2Inputs) -> BatchPEARL:
    cfg, spec = x.cfg, x.spec
    return BatchPEARL(spec.obs_dim, spec.act_dim, spec.max_action, cfg.pearl,
                      cfg.distill.encoder_hidden, x.batches, cfg.seed, lr=cfg.pearl.lr,
                      parallel=x.parallel, device=x.device)


@builds("single_task_bcq")
def _single_task(x: Stage2Inputs) -> SingleTaskBCQ:
    index = x.cfg.stage2.single_task_index
    if not 0 <= index < len(x.keys):
        raise ConfigError(f"stage2.single_task_index must be in 0..{len(x.keys) - 1}, got {index}")
    return SingleTaskBCQ(x.teacher(index))


def build_algorithm(cfg: ExperimentConfig, root: str | Path, data_dir: str | Path,
                    keys: list[dict], local: list[int], world_size: int = 1,
                    gather=None, grad_sync=None,
                    device: torch.device | str | None = None) -> Stage2Method:
    """The stage-2 algorithm of `cfg.method` over the `local` tasks of len(keys) training tasks,
    on `device` (default: cfg.device resolved in this process)."""
    if cfg.method not in BUILDERS:
        raise ConfigError(f"unknown method {cfg.method!r}; expected one of: {', '.join(BUILDERS)}")
    parallel = DataParallel(list(local), len(keys), world_size, grad_sync=grad_sync,
                            **({"gather": gather} if gather is not None else {}))
    device = resolve_device(cfg.device) if device is None else torch.device(device)
    inputs = Stage2Inputs(cfg, ArtifactStore(root), Path(data_dir), keys, parallel, device)
    return BUILDERS[cfg.method](inputs)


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
    return played_tasks(cfg.distribution, ev.split, ev.max_tasks)


# evaluation task i plays its episodes from seed + TASK_SEED_STRIDE * i on (episode e: + e)
TASK_SEED_STRIDE = 1000


def draw_seeds(seed: int, draws: int, episodes: int) -> list[int]:
    """The seeds of `draws` repeats of the protocol from `seed`: draw d starts at
    seed + d * episodes, so that no two draws share an episode's reset seed on any task."""
    if draws * episodes > TASK_SEED_STRIDE:
        raise ConfigError(f"--draws: at most {TASK_SEED_STRIDE // episodes} draws of "
                          f"{episodes} episodes, got {draws}")
    return [seed + d * episodes for d in range(draws)]


@ray.remote(num_cpus=1)
def _evaluate_remote(policy, distribution, task, horizon, episodes, report_from, seed, env_options):
    set_torch_threads()
    import mtbrl.envs  # noqa: F401

    env = make_env(distribution, task=task, horizon=horizon, **env_options)
    return evaluate_task(policy, env, episodes, report_from, seed)


class Evaluation:
    """Alg. 5's returns on every evaluation task, under way: Ray remote tasks (`refs`) or
    already computed in this process (`returns`)."""

    def __init__(self, refs: list | None = None, returns: list | None = None):
        self._refs, self._returns = refs, returns

    def ready(self) -> bool:
        """Whether `result()` would return without waiting."""
        if self._returns is not None:
            return True
        _, waiting = ray.wait(self._refs, num_returns=len(self._refs), timeout=0)
        return not waiting

    def result(self) -> list:
        if self._returns is None:
            self._returns = ray.get(self._refs)
        return self._returns


def start_evaluation(policy, cfg: ExperimentConfig, seed: int, cpus: float | None = 1,
                     placement_group=None, protocol: EvalConfig | None = None) -> Evaluation:
    """Alg. 5 on every evaluation task, one Ray remote task of `cpus` CPUs per task (in
    `placement_group` when given: a Tune trial's reservation), or with cpus=None one after
    another in this process (where no CPU is reserved for child tasks), done before this
    returns; `protocol` (default cfg.evaluation) says how many episodes on how many tasks.
    `policy` may be a list of one policy per evaluation task (e.g. `FixedZPolicy`s, each at its
    task's own z). The weights are copied to the CPU first: evaluation runs on CPUs wherever
    the policy was trained, and training may go on while the remote tasks run."""
    ev = protocol or cfg.evaluation
    tasks = evaluation_tasks(cfg, ev)
    env_options = to_dict(cfg.env)
    if isinstance(policy, (list, tuple)):
        if len(policy) != len(tasks):
            raise ConfigError(f"start_evaluation: {len(policy)} policies for {len(tasks)} "
                              f"{ev.split} tasks of {cfg.distribution}; expected one per task")
        policies = [copy.deepcopy(p).to("cpu") for p in policy]
    else:
        policies = [copy.deepcopy(policy).to("cpu")] * len(tasks)
    if cpus is None:
        import mtbrl.envs  # noqa: F401

        return Evaluation(returns=[
            evaluate_task(copy.deepcopy(p), make_env(cfg.distribution, task=task,
                                                     horizon=ev.horizon, **env_options),
                          ev.episodes, ev.report_from, seed + TASK_SEED_STRIDE * i)
            for i, (p, task) in enumerate(zip(policies, tasks))])
    options = {"num_cpus": cpus}
    if placement_group is not None:
        from ray.util.scheduling_strategies import PlacementGroupSchedulingStrategy

        options["scheduling_strategy"] = PlacementGroupSchedulingStrategy(placement_group)
    refs = {id(p): ray.put(p) for p in policies}  # one copy in the object store per policy
    return Evaluation(refs=[_evaluate_remote.options(**options).remote(
                               refs[id(p)], cfg.distribution, task, ev.horizon, ev.episodes,
                               ev.report_from, seed + TASK_SEED_STRIDE * i, env_options)
                            for i, (p, task) in enumerate(zip(policies, tasks))])


def evaluate_policy(policy, cfg: ExperimentConfig, seed: int, cpus: float | None = 1,
                    placement_group=None, protocol: EvalConfig | None = None) -> list:
    """`start_evaluation`'s returns, waited for."""
    return start_evaluation(policy, cfg, seed, cpus, placement_group, protocol).result()
