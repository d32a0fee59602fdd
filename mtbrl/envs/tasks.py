"""Task sets, task sampling and task validation (SPEC.md, "Task distributions").

A task is kept in the JSON form of ``assets/mbml_tasks.json`` (a copy of the paper's published task
parameters): a float (HalfCheetahVel's target velocity, the direction angle of AntDir / HumanoidDir(-M)),
a list ``[x, y]`` (the goal of AntGoal / UmazeGoal-M), or for WalkerParam a dict of nested lists holding the
absolute values of the Walker2d-v5 model arrays ``body_mass`` (8, 1), ``body_inertia`` (8, 3),
``dof_damping`` (9, 1) and ``geom_friction`` (8, 3).
"""

from __future__ import annotations

import copy
import functools
import json
import math
from collections.abc import Mapping
from importlib import resources
from typing import Any

import mujoco
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import expand_model_path

from mtbrl.envs.spec import CONTACT_FORCES, DISTRIBUTIONS, get_distribution
from mtbrl.errors import TaskError


@functools.cache
def walker_defaults() -> dict[str, np.ndarray]:
    """The Walker2d-v5 model's own values of the four WalkerParam arrays, as read-only 2-d arrays."""
    model = mujoco.MjModel.from_xml_path(expand_model_path("walker2d_v5.xml"))
    defaults = {}
    for key in ("body_mass", "body_inertia", "dof_damping", "geom_friction"):
        value = np.array(getattr(model, key), dtype=np.float64)
        value = value.reshape(len(value), -1)
        value.flags.writeable = False
        defaults[key] = value
    return defaults


def _load_tasks() -> dict[str, Any]:
    text = resources.files("mtbrl.envs").joinpath("assets", "mbml_tasks.json").read_text(encoding="utf-8")
    return json.loads(text)["distributions"]


def task_set(name: str, split: str) -> list:
    """The paper's tasks of ``split`` ("train", "test" or "ood") for ``name``, in file order (SPEC.md)."""
    spec = get_distribution(name)
    if split not in spec.splits:
        raise TaskError(f"split {split!r} does not exist for {name}; available: {', '.join(spec.splits)}")
    return [check_task(name, task) for task in _load_tasks()[name][split]]


def _as_array(value: Any) -> np.ndarray | None:
    """``value`` as a float array, or None when it is not numeric (strings, ragged lists, booleans)."""
    try:
        array = np.asarray(value)
    except (ValueError, TypeError):
        return None
    return array.astype(np.float64) if array.dtype.kind in "iuf" else None


def _describe(value: Any) -> str:
    array = _as_array(value)
    if array is None:
        return type(value).__name__
    return f"array of shape {array.shape}" if array.ndim else f"{float(array)!r}"


def _check_finite(name: str, what: str, array: np.ndarray, non_negative: bool = False) -> None:
    if not np.all(np.isfinite(array)):
        raise TaskError(f"{name} task {what} must be finite, got {array.tolist()}")
    if non_negative and np.any(array < 0):
        raise TaskError(f"{name} task {what} must be non-negative, got a minimum of {array.min()}")


def _check_params(name: str, task: Any) -> dict[str, list]:
    defaults = walker_defaults()
    expected = ", ".join(defaults)
    if not isinstance(task, Mapping):
        raise TaskError(f"{name} task must be a dict with keys {expected}, got {type(task).__name__}")
    unknown = sorted(set(map(str, task)) - set(defaults))
    if unknown:
        raise TaskError(f"{name} task has unknown key(s) {', '.join(unknown)}; expected: {expected}")
    missing = [key for key in defaults if key not in task]
    if missing:
        raise TaskError(f"{name} task is missing key(s) {', '.join(missing)}; expected: {expected}")
    normalised = {}
    for key, default in defaults.items():
        array = _as_array(task[key])
        if array is None or array.shape != default.shape:
            got = "a non-numeric value" if array is None else str(array.shape)
            raise TaskError(f"{name} task key {key!r} must have shape {default.shape}, got {got}")
        _check_finite(name, f"key {key!r}", array, non_negative=True)
        normalised[key] = array.tolist()
    return normalised


def check_task(name: str, task: Any) -> float | list[float] | dict[str, list]:
    """Validate ``task`` for distribution ``name`` and return it in JSON form; raises TaskError."""
    spec = get_distribution(name)
    if spec.task_form == "params":
        return _check_params(name, task)
    array = _as_array(task)
    if spec.task_form == "scalar":
        if array is None or array.shape != ():
            raise TaskError(f"{name} task must be a single float ({spec.task_meaning}), got {_describe(task)}")
        _check_finite(name, spec.task_meaning, array)
        return float(array)
    if array is None or array.shape != (2,):
        raise TaskError(f"{name} task must be a {spec.task_meaning} [x, y] of 2 floats, got {_describe(task)}")
    _check_finite(name, spec.task_meaning, array)
    return array.tolist()


def _sample_params(rng: np.random.Generator, n: int, ood: bool) -> list[dict[str, list]]:
    """WalkerParam: each element scaled by 1.5**u (damping 1.3**u), u ~ U(-2, 2); OOD |u| ~ U(2, 3)."""
    tasks = []
    for _ in range(n):
        task = {}
        for key, default in walker_defaults().items():
            if ood:
                u = rng.uniform(2.0, 3.0, default.shape) * rng.choice((-1.0, 1.0), default.shape)
            else:
                u = rng.uniform(-2.0, 2.0, default.shape)
            task[key] = (default * (1.3 if key == "dof_damping" else 1.5) ** u).tolist()
        tasks.append(task)
    return tasks


def _directions(rng: np.random.Generator, n: int, ood: bool) -> np.ndarray:
    """Angles U(0, 2*pi/3); OOD U(2*pi/3, pi) (consistent with the paper's sets)."""
    return rng.uniform(2 * math.pi / 3, math.pi, n) if ood else rng.uniform(0.0, 2 * math.pi / 3, n)


HALF_CHEETAH_VELOCITIES = {"train": (0.0, 1.5), "test": (0.5, 1.5), "ood": (1.5, 2.5)}


def sample_tasks(name: str, n: int, seed: int | None = None, split: str = "train") -> list:
    """``n`` fresh tasks of ``split`` ("train", "test" or "ood") from ``name``'s distribution
    (deterministic in ``seed``), in JSON form.

    HalfCheetahVel g ~ U(0, 1.5) for training tasks and U(0.5, 1.5) for test tasks, as the official
    generator drew them, OOD U(1.5, 2.5); AntDir, HumanoidDir(-M): angle, see ``_directions``; AntGoal:
    angle as AntDir, radius 3*sqrt(U(0, 1)); UmazeGoal-M (no OOD): the first ceil(n/2) goals with
    x ~ U(0.4, 1.2), the rest x ~ U(2.4, 3.2), y ~ U(1, 2); WalkerParam: see ``_sample_params``. Apart
    from HalfCheetahVel, training and test tasks come from the same distribution.
    """
    spec = get_distribution(name)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise TaskError(f"number of tasks must be a non-negative integer, got {n!r}")
    if split not in spec.splits:
        if split == "ood":
            raise TaskError(f"{name} has no out-of-distribution tasks; available splits: "
                            f"{', '.join(spec.splits)}")
        raise TaskError(f"split {split!r} does not exist for {name}; available: {', '.join(spec.splits)}")
    ood = split == "ood"
    rng = np.random.default_rng(seed)
    if name == "WalkerParam":
        return _sample_params(rng, n, ood)
    if name == "HalfCheetahVel":
        return rng.uniform(*HALF_CHEETAH_VELOCITIES[split], n).tolist()
    if name == "AntGoal":
        angle = _directions(rng, n, ood)
        radius = 3.0 * np.sqrt(rng.uniform(0.0, 1.0, n))
        return np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1).tolist()
    if name == "UmazeGoal-M":
        low = (n + 1) // 2
        x = np.concatenate([rng.uniform(0.4, 1.2, low), rng.uniform(2.4, 3.2, n - low)])
        return np.stack([x, rng.uniform(1.0, 2.0, n)], axis=1).tolist()
    return _directions(rng, n, ood).tolist()


def describe_distributions() -> list[dict[str, Any]]:
    """One summary dict per distribution: name, dims, horizon, differs_in and the task-set sizes."""
    tasks = _load_tasks()
    return [
        {
            "name": spec.name, "obs_dim": spec.obs_dim, "act_dim": spec.act_dim, "horizon": spec.horizon,
            "differs_in": spec.differs_in,
            **{f"n_{split}": len(tasks[spec.name].get(split, [])) for split in ("train", "test", "ood")},
        }
        for spec in DISTRIBUTIONS.values()
    ]


class TaskEnvMixin:
    """``set_task`` / ``task`` for the environments; subclasses set ``distribution`` and ``_apply_task``."""

    distribution: str

    def _init_task(self, task: Any) -> None:
        """``task=None`` means the first training task (WalkerParam overrides: the model's defaults)."""
        self.set_task(task_set(self.distribution, "train")[0] if task is None else task)

    def set_task(self, task: Any) -> None:
        """Switch to ``task`` in place (validated by ``check_task``); takes effect from the next step."""
        self._task = check_task(self.distribution, task)
        self._apply_task()

    def _apply_task(self) -> None:
        raise NotImplementedError

    def _set_contact_forces(self, contact_forces: str) -> None:
        """The ``contact_forces`` env option (see ``locomotion.py``); raises TaskError on another value."""
        if contact_forces not in CONTACT_FORCES:
            raise TaskError(f"contact_forces must be one of {', '.join(CONTACT_FORCES)}, got {contact_forces!r}")
        self._contact_forces = contact_forces

    def _finish(self, terms: dict, info: dict, terminated: bool = False):
        """The step's return: reward = the sum of its named terms, all of them also in ``info``."""
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), float(sum(terms.values())), terminated, False, {**info, **terms}

    def _planar_info(self, xy_velocity) -> dict:
        return {"x_position": self.data.qpos[0], "y_position": self.data.qpos[1],
                "x_velocity": xy_velocity[0], "y_velocity": xy_velocity[1]}

    @property
    def task(self) -> float | list[float] | dict[str, list]:
        """The current task in JSON form (a copy)."""
        return copy.deepcopy(self._task)
