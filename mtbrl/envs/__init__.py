"""The multi-task environments of SPEC.md's "Task distributions", registered with gymnasium on import.

``gymnasium.make("mtbrl/AntDir-v0", task=1.2)`` works once this package is imported; ``make_env`` adds the
horizon override and seeding. Tasks are in the JSON form of ``assets/mbml_tasks.json`` (see ``tasks.py``).
"""

from __future__ import annotations

import numbers
import warnings
from typing import Any

import gymnasium

from mtbrl.envs.spec import DISTRIBUTIONS, DistributionSpec, get_distribution
from mtbrl.envs.tasks import check_task, describe_distributions, sample_tasks, task_set
from mtbrl.errors import TaskError

__all__ = [
    "DISTRIBUTIONS", "DistributionSpec", "check_task", "describe_distributions", "get_distribution",
    "make_env", "sample_tasks", "task_set",
]


def _register() -> None:
    """Register every distribution's env id once (importing again or reloading neither warns nor fails)."""
    for spec in DISTRIBUTIONS.values():
        if spec.env_id not in gymnasium.registry:
            gymnasium.register(id=spec.env_id, entry_point=spec.entry_point, max_episode_steps=spec.horizon)


class MujocoWarning(RuntimeWarning):
    """A warning of the MuJoCo engine (e.g. a deprecated attribute in a model file)."""


def _mujoco_warning(message: str) -> None:
    warnings.warn(f"MuJoCo: {message}", MujocoWarning, stacklevel=2)


def _route_mujoco_warnings() -> None:
    """MuJoCo's default warning handler appends every warning to MUJOCO_LOG.TXT in the working
    directory (gymnasium's half_cheetah.xml alone triggers one per env). Send them to Python's
    `warnings` instead (shown once, filterable), unless the program installed its own handler."""
    try:
        import mujoco
    except ImportError:  # pragma: no cover - mujoco is a dependency
        return
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_mujoco_warning)


def make_env(name: str, task: Any = None, horizon: int | None = None, seed: int | None = None,
             **env_kwargs: Any) -> gymnasium.Env:
    """``gymnasium.make`` of distribution ``name`` on ``task`` (None: the first training task; WalkerParam:
    the model's defaults), truncated after ``horizon`` steps (None: the distribution's H). With ``seed`` the
    env is reset once with it and its action space seeded. ``env_kwargs`` (e.g. render_mode) go to the env.
    """
    spec = get_distribution(name)
    if horizon is not None and (isinstance(horizon, bool) or not isinstance(horizon, numbers.Integral) or horizon < 1):
        raise TaskError(f"horizon must be a positive integer, got {horizon!r}")
    env = gymnasium.make(spec.env_id, task=task, max_episode_steps=int(horizon or spec.horizon), **env_kwargs)
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


_register()
_route_mujoco_warnings()
