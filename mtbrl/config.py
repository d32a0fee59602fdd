"""Typed configs for every stage, the three presets, YAML in and YAML out.

Every tuned number lives in `mtbrl/presets/<preset>.yaml` (a `defaults` block and optional
per-distribution `distributions:` overrides), over the per-distribution constants of each
distribution's spec (`mtbrl/envs/spec.py`: Table 9's interactions, the SAC and BCQ lengths, Table 2's
thresholds, batch PEARL's context size and KL weight); this module only knows the shapes. Unknown
keys and wrong types are a `ConfigError` naming the file and the dotted key, raised before anything
runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field, is_dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import yaml

from mtbrl.configio import (LATER, NOT_KEY, _set_dotted, from_dict, key_dict, read_yaml,  # noqa: F401
                            stable_hash, to_dict, yaml_error)
from mtbrl.errors import ConfigError
from mtbrl.methods import DISTILL_METHODS, METHODS  # noqa: F401  (re-exported)
from mtbrl.ranges import (RANGES, Range, check_ranges, check_resources,  # noqa: F401
                          numeric_settings, range_of)

PRESETS = ("tiny", "quickstart", "paper")
# `init`: "torch" (PyTorch's default) or "rlkit", the official networks' (mtbrl/nets/mlp.py)
Init = Literal["torch", "rlkit"]
# "auto": bf16 where the device multiplies bf16 natively (nets/device.py, native_bf16), else fp32
Precision = Literal["fp32", "bf16", "auto"]
TripletDistance = Literal["kl", "mean"]  # the keys of algos/triplet.py DISTANCES
TripletForm = Literal["hinge", "pull"]  # the keys of algos/triplet.py FORMS


@dataclass(frozen=True)
class EnvConfig:
    """How every environment of a run is built (`make_env`'s options, SPEC.md "Fidelity").

    contact_forces "zero": cfrc_ext is never computed, as under mujoco-py 2.0 in the official runs
    (Ant and Humanoid contact costs and contact observations 0); "live": gymnasium v5's.
    """

    contact_forces: Literal["zero", "live"] = "zero"
TRANSFER_METHODS = ("mbml_init", "sac_scratch", "sac_variant")  # algos/transfer.py implements them


@dataclass(frozen=True)
class SACConfig:
    """Soft actor-critic (Haarnoja et al. 2018) with automatic entropy tuning."""

    policy_hidden: tuple[int, ...] = (256, 256)
    q_hidden: tuple[int, ...] = (256, 256)
    lr: float = 3e-4
    tau: float = 5e-3
    gamma: float = 0.99
    batch_size: int = 256
    init_alpha: float = 1.0
    reward_scale: float = 1.0
    # Alg. 9 / appendix J.2: both critics identically initialised, trained on different batches,
    # and a target policy that the acting policy is replaced by after each update.
    separate_critic_batches: bool = False
    policy_target_rate: float | None = None


@dataclass(frozen=True)
class CollectConfig:
    """Stage 0: one SAC run per task; the batch is the first `interactions` transitions."""

    interactions: int = 60_000
    sac_steps: int = 60_000
    random_steps: int = 10_000
    updates_per_step: int = 1
    horizon: int | None = None  # None: the distribution's horizon (only `tiny` shortens it)
    # tasks trained together as one batched SAC inside one Ray task (1: a Ray task per task)
    tasks_per_worker: int = 1
    num_gpus: float = 0.0  # per Ray task; where the work runs, not what it makes: not in the data key
    # steps between checkpoints of a Ray task's SACs (0: none); in no key (what it makes is the same)
    checkpoint_every: int = field(default=10_000, metadata=NOT_KEY)
    sac: SACConfig = field(default_factory=SACConfig)


@dataclass(frozen=True)
class BCQConfig:
    """BCQ (Fujimoto et al. 2019), reference sizes; lr lowered to 3e-4 as in the paper (C.1)."""

    actor_hidden: tuple[int, ...] = (400, 300)
    critic_hidden: tuple[int, ...] = (400, 300)
    vae_hidden: tuple[int, ...] = (750, 750)
    lr: float = 3e-4
    batch_size: int = 100
    gamma: float = 0.99
    tau: float = 0.005
    phi: float = 0.05
    lmbda: float = 0.75
    n_candidates: int = 10
    steps: int = 50_000
    # Uses the environment during "batch" training, as the official code did: off by default.
    select_best_by_online_return: bool = False
    eval_every: int = 5_000
    eval_episodes: int = 1
    # "bf16": the VAE (encoder and decoder; the target's n_candidates samples) under bf16 autocast,
    # the critics and the perturbation network in fp32. Not the official code's (fp32 throughout).
    # A teacher's decoder is read by stage 2 (algos/distill.py) as its network, in fp32. "auto":
    # bf16 only where the device has native bf16 matmuls (a CPU without AMX or AVX512-BF16
    # emulates them, 30-60x slower than fp32: docs/benchmarks.md), else fp32.
    vae_precision: Precision = field(default="fp32", metadata=LATER)


@dataclass(frozen=True)
class EnsembleConfig:
    """An ensemble of regressors (s, a) -> target (Alg. 2, Table 3)."""

    members: int = 20
    hidden: tuple[int, ...] = (128,)
    lr: float = 3e-4
    batch_size: int = 128
    steps: int = 4_000
    init: Init = "torch"


@dataclass(frozen=True)
class TeachersConfig:
    """Stage 1 per task: the BCQ teacher, the reward ensemble, the next-state ensemble."""

    bcq: BCQConfig = field(default_factory=BCQConfig)
    reward_ensemble: EnsembleConfig = field(default_factory=EnsembleConfig)
    next_state_ensemble: EnsembleConfig = field(
        default_factory=lambda: EnsembleConfig(hidden=(256,) * 6, steps=20_000))
    checkpoint_every: int = 5_000
    # BCQ teachers trained together as one batched model inside one Ray task (1: a task each;
    # None: all of them where the Ray tasks get a GPU, one kernel for K tasks, else 1)
    tasks_per_worker: int | None = None
    num_gpus: float = 0.0  # per Ray task


@dataclass(frozen=True)
class DistillConfig:
    """Stage 2, Alg. 4: distillation with relabelling and the triplet loss (Table 2, C.4)."""

    latent_dim: int = 20
    encoder_hidden: tuple[int, ...] = (200, 200, 200)
    q_hidden: tuple[int, ...] = (1024,) * 9
    g_hidden: tuple[int, ...] = (1024,) * 7
    xi_hidden: tuple[int, ...] = (1024,) * 8
    lr: float = 3e-4
    batch_size: int = 128
    context_size: int = 64
    beta: float = 0.1
    margin: float = 2.0
    reward_threshold: float = 0.05
    next_state_threshold: float | None = None
    triplet_anchor: Literal["accepted", "sampled"] = "accepted"  # code / Eq. 13's x_{j->i}
    kl_reduction: Literal["sum", "mean"] = "sum"  # code sums over tasks; Eq. 14 + line 22 average
    n_candidates: int = 10
    nr_contexts: int = 10  # "no_relabelling": candidate contexts per task (Table 5)
    full_context_size: int = 128  # "no_relabelling" and "neither" (Tables 5, 7)
    precision: Precision = "fp32"  # the distillation step under bf16 autocast; "auto" as BCQ's
    compile: bool = False  # torch.compile the step's networks: faster steps, minutes to compile
    init: Init = "torch"  # q_phi and the students Q_D, G_D, xi_D
    standardise: bool = False  # inputs standardised by the data's statistics (not the official code's)
    # the z of G_D and xi_D in Eq. 15-16 and of every head when acting (Alg. 5): a posterior sample
    # (the paper and code) or the posterior mean ("mean": not the paper's; Q_D and the encoder still
    # train on the sample), so G_D is fitted at the z it acts with (docs/benchmarks.md)
    policy_z: Literal["sample", "mean"] = field(default="sample", metadata=LATER)
    # the learning rate over the run's stage2.epochs x steps_per_epoch steps: constant (the paper
    # and code) or a cosine from `lr` down to 0 at the last step (not the paper's)
    lr_schedule: Literal["constant", "cosine"] = field(default="constant", metadata=LATER)
    # d(p, q) of Eq. 13 and of the hardest-pair mining (algos/triplet.py DISTANCES): the KL (the
    # paper and code) or half the squared distance between the posterior means ("mean": not the
    # paper's), which a sharper posterior does not enlarge
    triplet_distance: TripletDistance = field(default="kl", metadata=LATER)
    # Eq. 13's hinge on d(a, p) - d(a, n) + m (the paper and code) or d(a, p) alone ("pull": not
    # the paper's), which goes on penalising a per-batch code once the margin is met
    triplet_form: TripletForm = field(default="hinge", metadata=LATER)


@dataclass(frozen=True)
class ContextualBCQConfig:
    """Alg. 7: BCQ with the task encoder in every network; sized as Q_D, G_D, xi_D (C.2)."""

    critic_hidden: tuple[int, ...] = (1024,) * 9
    vae_hidden: tuple[int, ...] = (1024,) * 7
    actor_hidden: tuple[int, ...] = (1024,) * 8
    context_size: int = 128
    batch_size: int = 128  # transitions per task per step: the official in_mdp_batch_size
    vae_trains_encoder: bool = False  # Alg. 7 line 14: TD loss only; the code also let the VAE in
    standardise: bool = False  # as DistillConfig.standardise: s and the context standardised
    # as BCQConfig.vae_precision, for this VAE
    vae_precision: Precision = field(default="fp32", metadata=LATER)


@dataclass(frozen=True)
class PEARLConfig:
    """Alg. 6: PEARL's SAC with the context encoder, in the batch setting."""

    latent_dim: int = 5
    hidden: tuple[int, ...] = (300, 300, 300)
    reward_scale: float = 5.0  # with the fixed entropy weight 1 of PEARL's SAC
    # per distribution in every preset (the spec's pearl_context_size, pearl_kl_weight)
    context_size: int = 128
    kl_weight: float = 0.1
    batch_size: int = 256
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005  # the target V's rate
    policy_mean_reg: float = 1e-3  # weights of mean(mu^2) and mean(log sigma^2) in the policy loss
    policy_log_std_reg: float = 1e-3
    standardise: bool = False  # as DistillConfig.standardise: s and the context standardised


@dataclass(frozen=True)
class Stage2Config:
    """The schedule shared by every stage-2 method (1000 epochs x 100 steps in the paper)."""

    epochs: int = 1000
    steps_per_epoch: int = 100
    eval_every: int = 1
    num_workers: int = 1
    cpus_per_worker: int = 1
    # per Train worker, or per Tune trial that runs in-process; a fraction lets several small
    # trials share one GPU (NCCL needs a whole GPU per worker when num_workers > 1)
    gpus_per_worker: float = 0.0
    single_task_index: int = 0  # "single_task_bcq" (appendix G): the training task whose teacher acts


@dataclass(frozen=True)
class EvalConfig:
    """Alg. 5: episodes per test task, context accumulating; mean of episodes report_from..end."""

    episodes: int = 5
    report_from: int = 3
    horizon: int | None = None
    split: Literal["train", "test", "ood"] = "test"
    max_tasks: int | None = None
    # The cheaper protocol of the evaluations before the last epoch (every stage2.eval_every
    # epochs), so that a short run still draws a learning curve; the last epoch always runs the
    # protocol above, the one the final table reports. None: as the protocol above.
    intermediate_episodes: int | None = None
    intermediate_report_from: int | None = None
    intermediate_max_tasks: int | None = None


@dataclass(frozen=True)
class TransferConfig:
    """Alg. 8-9 and appendix J: SAC on an unseen task initialised by the multi-task policy."""

    imitation_transitions: int = 10_000
    imitation_steps: int = 10_000
    env_steps: int = 200_000
    random_steps: int = 0
    # transitions of the acting policy (the imitated one for mbml_init, the untrained one for the
    # references) before the first gradient step: the official min_num_steps_before_training
    warmup_steps: int = 10_000
    eval_every: int = 5_000
    eval_episodes: int = 1
    max_tasks: int | None = None
    methods: tuple[str, ...] = ("mbml_init", "sac_scratch", "sac_variant")
    num_gpus: float = 0.0  # per transfer Ray task (none inside a Tune trial: its own reservation)
    sac: SACConfig = field(default_factory=lambda: SACConfig(
        q_hidden=(1024,) * 9, separate_critic_batches=True, policy_target_rate=0.1))


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything one run needs: a distribution, a preset's numbers, a method and seeds."""

    distribution: str = "HalfCheetahVel"
    preset: str = "paper"
    method: str = "full"
    seed: int = 0
    data_seed: int = 0
    n_train_tasks: int | None = None  # None: every training task of the paper's set
    # auto: a GPU where the process has one (inside Ray: where Ray gave it one), else the CPU;
    # cuda:N picks GPU N in-process (inside Ray tasks and workers Ray picks). bf16 autocast
    # follows the device; fp32 matmuls run as TF32 on CUDA.
    device: str = "auto"
    env: EnvConfig = field(default_factory=EnvConfig)
    collect: CollectConfig = field(default_factory=CollectConfig)
    teachers: TeachersConfig = field(default_factory=TeachersConfig)
    distill: DistillConfig = field(default_factory=DistillConfig)
    contextual_bcq: ContextualBCQConfig = field(default_factory=ContextualBCQConfig)
    pearl: PEARLConfig = field(default_factory=PEARLConfig)
    stage2: Stage2Config = field(default_factory=Stage2Config)
    evaluation: EvalConfig = field(default_factory=EvalConfig)
    transfer: TransferConfig = field(default_factory=TransferConfig)

    def replace(self, overrides: dict[str, Any], where: str = "overrides") -> "ExperimentConfig":
        """A copy with dotted keys replaced, e.g. {"distill.margin": 4.0}; validated."""
        data = to_dict(self)
        for key, value in overrides.items():
            _set_dotted(data, key, value, where)
        return validate(from_dict(ExperimentConfig, data, where), where)

    def section_hash(self, *sections: str) -> str:
        """A short content hash of the named sections (the artifact cache key material)."""
        payload = {name: key_dict(getattr(self, name)) if is_dataclass(getattr(self, name))
                   else getattr(self, name) for name in sections}
        return stable_hash(payload)


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for key, value in over.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(
            out.get(key), dict) else value
    return out


def preset_path(preset: str) -> Path:
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset '{preset}'; expected one of: {', '.join(PRESETS)}")
    return Path(str(resources.files("mtbrl") / "presets" / f"{preset}.yaml"))


def distribution_constants(distribution: str) -> dict:
    """The per-distribution constants of `distribution`'s spec (mtbrl/envs/spec.py, their one
    place) as the config keys they set: the layer under every preset, which changes only scale."""
    from mtbrl.envs import get_distribution

    spec = get_distribution(distribution)  # unknown names fail here, with the list of known ones
    return {"collect": {"interactions": spec.interactions, "sac_steps": spec.sac_steps},
            "teachers": {"bcq": {"steps": spec.bcq_steps}},
            "distill": {"reward_threshold": spec.reward_threshold,
                        "next_state_threshold": spec.next_state_threshold},
            "pearl": {"context_size": spec.pearl_context_size, "kl_weight": spec.pearl_kl_weight},
            "transfer": {"env_steps": spec.transfer_env_steps}}


# The lengths a smaller preset may set for every distribution at once, as (section, key): a
# preset scales them down, never beyond the distribution's own (UmazeGoal-M keeps 30K of its SAC's
# 60K steps where the quickstart keeps 60K of HalfCheetahVel's).
CAPPED = (("collect", "interactions"), ("collect", "sac_steps"), ("teachers", "bcq", "steps"))


def _cap(data: dict, constants: dict) -> dict:
    """`data` with each CAPPED length at most the distribution's constant."""
    for path in CAPPED:
        node, limit = data, constants
        for key in path[:-1]:
            node, limit = node[key], limit[key]
        node[path[-1]] = min(node[path[-1]], limit[path[-1]])
    return data


def load_preset(preset: str, distribution: str, **top: Any) -> ExperimentConfig:
    """The distribution's constants, then the preset's defaults and its per-distribution
    overrides (each CAPPED length at most the constant), then `top` keys (uncapped)."""
    constants = distribution_constants(distribution)
    path = preset_path(preset)
    raw = yaml.safe_load(path.read_text()) or {}
    unknown = set(raw) - {"defaults", "distributions"}
    if unknown:
        raise ConfigError(f"{path.name}: unknown key '{sorted(unknown)[0]}'; "
                          "expected one of: defaults, distributions")
    data = _cap(_merge(_merge(constants, raw.get("defaults", {})),
                       (raw.get("distributions") or {}).get(distribution, {})), constants)
    data = _merge(data, {"distribution": distribution, "preset": preset, **top})
    return validate(from_dict(ExperimentConfig, data, path.name), path.name)


def validate(cfg: ExperimentConfig, where: str = "config") -> ExperimentConfig:
    """Cross-field checks that the types alone cannot express."""
    from mtbrl.envs import get_distribution, task_set

    spec = get_distribution(cfg.distribution)
    if cfg.method not in METHODS:
        raise ConfigError(f"{where}: method must be one of {list(METHODS)}, got '{cfg.method}'")
    check_ranges(cfg, where)
    n_train = len(task_set(cfg.distribution, "train"))
    if cfg.n_train_tasks is not None and cfg.n_train_tasks > n_train:
        raise ConfigError(f"{where}: n_train_tasks must be in 1..{n_train} ({cfg.distribution} "
                          f"has {n_train} training tasks), got {cfg.n_train_tasks}")
    n_used = cfg.n_train_tasks or n_train
    if cfg.stage2.single_task_index >= n_used:
        raise ConfigError(f"{where}: stage2.single_task_index must be in 0..{n_used - 1} (the "
                          f"training tasks), got {cfg.stage2.single_task_index}")
    unknown = [m for m in cfg.transfer.methods if m not in TRANSFER_METHODS]
    if unknown or not cfg.transfer.methods:
        raise ConfigError(f"{where}: transfer.methods must be a non-empty list of "
                          f"{list(TRANSFER_METHODS)}, got {list(cfg.transfer.methods)}")
    if cfg.distill.next_state_threshold is not None and spec.differs_in != "dynamics":
        raise ConfigError(
            f"{where}: distill.next_state_threshold is set but {cfg.distribution}'s tasks differ "
            "only in reward (a next-state ensemble exists only where dynamics differ)")
    if cfg.collect.interactions > cfg.collect.sac_steps:
        raise ConfigError(f"{where}: collect.interactions ({cfg.collect.interactions}) exceeds "
                          f"collect.sac_steps ({cfg.collect.sac_steps})")
    ev = cfg.evaluation
    if not 1 <= ev.report_from <= ev.episodes:
        raise ConfigError(f"{where}: evaluation.report_from must be in 1..evaluation.episodes")
    episodes = ev.intermediate_episodes or ev.episodes
    if not 1 <= (ev.intermediate_report_from or min(ev.report_from, episodes)) <= episodes:
        raise ConfigError(f"{where}: evaluation.intermediate_report_from must be in "
                          f"1..evaluation.intermediate_episodes ({episodes})")
    check_resources(cfg, where)
    return cfg


def dump_yaml(cfg: ExperimentConfig) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)


def load_yaml(path: str | Path) -> ExperimentConfig:
    """Read a full experiment config written by `dump_yaml` (or by hand)."""
    path = Path(path)
    data = read_yaml(path, "config")
    return validate(from_dict(ExperimentConfig, data, str(path)), str(path))

