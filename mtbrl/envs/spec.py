"""The registry of task distributions (SPEC.md, "Task distributions").

Every number here is from SPEC.md's table; ``obs_dim``/``act_dim`` are those of the gymnasium v5 models
the environments are built on (see ``locomotion.py`` and ``umaze.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

from mtbrl.errors import TaskError


@dataclass(frozen=True)
class DistributionSpec:
    """One task distribution.

    ``task_form`` is how a task is written in ``mbml_tasks.json``: ``"scalar"`` (one float), ``"xy"``
    (a list ``[x, y]``) or ``"params"`` (a dict of model arrays); ``task_meaning`` names it in messages.
    """

    name: str
    env_id: str
    obs_dim: int
    act_dim: int
    max_action: float
    horizon: int
    differs_in: str
    splits: tuple[str, ...]
    entry_point: str
    task_form: str
    task_meaning: str


def _spec(name: str, cls: str, obs_dim: int, act_dim: int, max_action: float, horizon: int,
          task_form: str, task_meaning: str, *, differs_in: str = "reward",
          splits: tuple[str, ...] = ("train", "test", "ood"), module: str = "locomotion") -> DistributionSpec:
    return DistributionSpec(
        name=name, env_id=f"mtbrl/{name}-v0", obs_dim=obs_dim, act_dim=act_dim, max_action=max_action,
        horizon=horizon, differs_in=differs_in, splits=splits, entry_point=f"mtbrl.envs.{module}:{cls}",
        task_form=task_form, task_meaning=task_meaning,
    )


DISTRIBUTIONS: dict[str, DistributionSpec] = {
    s.name: s
    for s in (
        _spec("HalfCheetahVel", "HalfCheetahVelEnv", 20, 6, 1.0, 1000, "scalar", "target velocity"),
        _spec("AntDir", "AntDirEnv", 105, 8, 1.0, 200, "scalar", "direction angle in radians"),
        _spec("AntGoal", "AntGoalEnv", 107, 8, 1.0, 200, "xy", "goal position"),
        _spec("WalkerParam", "WalkerParamEnv", 17, 6, 1.0, 200, "params", "Walker2d model parameters",
              differs_in="dynamics"),
        _spec("HumanoidDir-M", "HumanoidDirMEnv", 348, 17, 0.4, 200, "scalar", "direction angle in radians"),
        _spec("HumanoidDir", "HumanoidDirEnv", 348, 17, 0.4, 200, "scalar", "direction angle in radians"),
        _spec("UmazeGoal-M", "UmazeGoalEnv", 4, 2, 1.0, 300, "xy", "goal position", splits=("train", "test"),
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
