"""The multi-task environments of SPEC.md's "Task distributions", registered with gymnasium on import.

``gymnasium.make("mtbrl/AntDir-v0", task=1.2)`` works once this package is imported (actions in the model's
control range); ``make_env``, what every learner uses, adds the action normalisation, the horizon override,
the ``contact_forces`` option and seeding. Tasks are in the JSON form of ``assets/mbml_tasks.json`` (see
``tasks.py``).
"""

from __future__ import annotations

import numbers
import warnings
from typing import Any

import gymnasium
import numpy as np
from gymnasium.wrappers import RescaleAction

from mtbrl.envs.spec import CONTACT_FORCES, DISTRIBUTIONS, DistributionSpec, get_distribution
from mtbrl.envs.tasks import check_task, describe_distributions, sample_tasks, task_set
from mtbrl.errors import TaskError

__all__ = [
    "CONTACT_FORCES", "DISTRIBUTIONS", "DistributionSpec", "action_metadata", "check_task",
    "describe_distributions", "get_distribution", "make_env", "sample_tasks", "task_set",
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
             contact_forces: str = "zero", **env_kwargs: Any) -> gymnasium.Env:
    """``gymnasium.make`` of distribution ``name`` on ``task`` (None: the first training task; WalkerParam:
    the model's defaults), truncated after ``horizon`` steps (None: the distribution's H). With ``seed`` the
    env is reset once with it and its action space seeded. ``contact_forces`` "zero" (the official runs)
    or "live" (gymnasium v5), see ``locomotion.py``; ``env_kwargs`` (e.g. render_mode) go to the env.

    Actions are normalised here, the one place, as the official NormalizedBoxEnv did: the env's action
    space is [-1, 1]^d (``spec.max_action``) and gymnasium's RescaleAction maps it affinely onto the
    model's control range (+-``spec.ctrl_range``), where the reward's control cost is computed. Where
    the control range already is [-1, 1] the env is returned unwrapped (the map would be the identity).
    """
    spec = get_distribution(name)
    if horizon is not None and (isinstance(horizon, bool) or not isinstance(horizon, numbers.Integral) or horizon < 1):
        raise TaskError(f"horizon must be a positive integer, got {horizon!r}")
    env = gymnasium.make(spec.env_id, task=task, max_episode_steps=int(horizon or spec.horizon),
                         contact_forces=contact_forces, **env_kwargs)
    space = env.action_space
    if not (np.all(space.low == -spec.max_action) and np.all(space.high == spec.max_action)):
        env = RescaleAction(env, np.float32(-spec.max_action), np.float32(spec.max_action))
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


def action_metadata(name: str) -> dict:
    """What a task batch's metadata records about its actions: normalised by ``make_env``."""
    spec = get_distribution(name)
    return {"normalised": True, "low": -spec.max_action, "high": spec.max_action,
            "ctrl_range": [-spec.ctrl_range, spec.ctrl_range]}


_register()
_route_mujoco_warnings()
