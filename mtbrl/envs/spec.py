"""The registry of task distributions (SPEC.md, "Task distributions").

Every number here is from SPEC.md's table; ``obs_dim``/``act_dim`` are those of the gymnasium v5 models
the environments are built on (see ``locomotion.py`` and ``umaze.py``). Each distribution's spec is the
one place for its per-distribution constants (Table 2's relabelling thresholds, Table 9's interactions,
the SAC and BCQ training lengths, batch PEARL's context size and KL weight): ``mtbrl.config.load_preset``
puts them under every preset, and a preset changes only the scale (the sizes that a smaller machine
needs), never these.
"""

from __future__ import annotations

from dataclasses import dataclass

from mtbrl.errors import TaskError

# make_env's ``contact_forces``: "zero" never computes cfrc_ext, as mujoco-py 2.0 (the official runs) did
# not, so contact costs and the contact block of the observation are 0; "live" is gymnasium v5's.
CONTACT_FORCES = ("zero", "live")


@dataclass(frozen=True)
class DistributionSpec:
    """One task distribution.

    ``task_form`` is how a task is written in ``mbml_tasks.json``: ``"scalar"`` (one float), ``"xy"``
    (a list ``[x, y]``) or ``"params"`` (a dict of model arrays); ``task_meaning`` names it in messages.
    ``max_action`` is the action bound every learner sees: 1, as ``make_env`` normalises actions to
    [-1, 1] (the official NormalizedBoxEnv); ``ctrl_range`` is the model's own control range (+-0.4
    for the humanoids) that the env rescales to and computes its control cost on.

    The per-distribution constants: ``interactions`` (transitions kept per task, Table 9), ``sac_steps``
    (SAC's length), ``bcq_steps`` (the official BCQ length), ``reward_threshold`` and
    ``next_state_threshold`` (Table 2's sigma thresholds; None where no next-state ensemble exists),
    ``pearl_context_size`` and ``pearl_kl_weight`` (batch PEARL's num_trans_context and kl_lambda in
    the official configs, SPEC.md "Fidelity"), ``transfer_env_steps`` (the length of the official
    transfer curves, figure 13: 350K env steps for Ant and Humanoid, 390 epochs of 1K env steps for
    WalkerParam, 50K for HalfCheetahVel; UmazeGoal-M had no transfer run and keeps the 200K of the
    paper's text).
    """

    name: str
    env_id: str
    obs_dim: int
    act_dim: int
    max_action: float
    ctrl_range: float
    horizon: int
    differs_in: str
    splits: tuple[str, ...]
    entry_point: str
    task_form: str
    task_meaning: str
    interactions: int
    sac_steps: int
    bcq_steps: int
    reward_threshold: float
    next_state_threshold: float | None
    pearl_context_size: int
    pearl_kl_weight: float
    transfer_env_steps: int


def _spec(name: str, cls: str, obs_dim: int, act_dim: int, ctrl_range: float, horizon: int,
          task_form: str, task_meaning: str, *, interactions: int, sac_steps: int, bcq_steps: int,
          reward_threshold: float, pearl_context_size: int, transfer_env_steps: int,
          pearl_kl_weight: float = 0.1,
          next_state_threshold: float | None = None,
          differs_in: str = "reward", splits: tuple[str, ...] = ("train", "test", "ood"),
          module: str = "locomotion") -> DistributionSpec:
    return DistributionSpec(
        name=name, env_id=f"mtbrl/{name}-v0", obs_dim=obs_dim, act_dim=act_dim, max_action=1.0,
        ctrl_range=ctrl_range, horizon=horizon, differs_in=differs_in, splits=splits,
        entry_point=f"mtbrl.envs.{module}:{cls}", task_form=task_form, task_meaning=task_meaning,
        interactions=interactions, sac_steps=sac_steps, bcq_steps=bcq_steps,
        reward_threshold=reward_threshold, next_state_threshold=next_state_threshold,
        pearl_context_size=pearl_context_size, pearl_kl_weight=pearl_kl_weight,
        transfer_env_steps=transfer_env_steps,
    )


DISTRIBUTIONS: dict[str, DistributionSpec] = {
    s.name: s
    for s in (
        _spec("HalfCheetahVel", "HalfCheetahVelEnv", 20, 6, 1.0, 1000, "scalar", "target velocity",
              interactions=60_000, sac_steps=60_000, bcq_steps=50_000, reward_threshold=0.05,
              pearl_context_size=100, transfer_env_steps=50_000),
        _spec("AntDir", "AntDirEnv", 105, 8, 1.0, 200, "scalar", "direction angle in radians",
              interactions=200_000, sac_steps=600_000, bcq_steps=125_000, reward_threshold=0.1,
              pearl_context_size=256, transfer_env_steps=350_000),
        _spec("AntGoal", "AntGoalEnv", 107, 8, 1.0, 200, "xy", "goal position",
              interactions=300_000, sac_steps=600_000, bcq_steps=100_000, reward_threshold=0.1,
              pearl_context_size=256, transfer_env_steps=350_000, pearl_kl_weight=1.0),
        _spec("WalkerParam", "WalkerParamEnv", 17, 6, 1.0, 200, "params", "Walker2d model parameters",
              interactions=300_000, sac_steps=400_000, bcq_steps=100_000, reward_threshold=0.1,
              pearl_context_size=100, transfer_env_steps=390_000, next_state_threshold=0.2,
              differs_in="dynamics"),
        _spec("HumanoidDir-M", "HumanoidDirMEnv", 348, 17, 0.4, 200, "scalar", "direction angle in radians",
              interactions=600_000, sac_steps=600_000, bcq_steps=250_000, reward_threshold=0.2,
              pearl_context_size=256, transfer_env_steps=350_000),
        # the original task (weight 0.25): the official BCQ ran 125K steps, HumanoidDir-M's 250K;
        # batch PEARL's context as HumanoidDir-M's (the official configs name only the -M one)
        _spec("HumanoidDir", "HumanoidDirEnv", 348, 17, 0.4, 200, "scalar", "direction angle in radians",
              interactions=600_000, sac_steps=600_000, bcq_steps=125_000, reward_threshold=0.2,
              pearl_context_size=256, transfer_env_steps=350_000),
        _spec("UmazeGoal-M", "UmazeGoalEnv", 4, 2, 1.0, 300, "xy", "goal position",
              interactions=30_000, sac_steps=60_000, bcq_steps=50_000, reward_threshold=0.02,
              pearl_context_size=128, transfer_env_steps=200_000, splits=("train", "test"),
              module="umaze"),
    )
}


def get_distribution(name: str) -> DistributionSpec:
    """The spec of distribution ``name``; raises TaskError naming the known ones otherwise."""
    try:
        return DISTRIBUTIONS[name]
    except (KeyError, TypeError):
        raise TaskError(
            f"unknown distribution {name!r}; expected one of: {', '.join(sorted(DISTRIBUTIONS))}"
        ) from None
