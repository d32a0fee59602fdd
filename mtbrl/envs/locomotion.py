"""The MuJoCo locomotion task distributions on gymnasium's v5 models (SPEC.md, "Task distributions").

Each environment subclasses gymnasium's v5 class (its XML asset, reset noise and observation) and
overrides ``step`` for the task's reward. ``info`` holds every reward term as ``reward_*``; the reward is
their sum. Survive bonuses are constants, paid on every step including a terminating one (SPEC.md's
formulas and the official code; gymnasium's v5 pays them only while healthy).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium import utils
from gymnasium.envs.mujoco.ant_v5 import AntEnv
from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
from gymnasium.envs.mujoco.humanoid_v5 import HumanoidEnv
from gymnasium.envs.mujoco.walker2d_v5 import Walker2dEnv
from gymnasium.spaces import Box

from mtbrl.envs.tasks import TaskEnvMixin, walker_defaults


def _unit(angle: float) -> np.ndarray:
    return np.array([np.cos(angle), np.sin(angle)])


class HalfCheetahVelEnv(TaskEnvMixin, HalfCheetahEnv):
    """HalfCheetah-v5 running at a target velocity g: reward -|v_x - g| - 0.05*sum(a^2), never terminates.

    Observation (20-d, the official code's): qpos[1:], qvel, the torso body position.
    """

    distribution = "HalfCheetahVel"

    def __init__(self, task: Any = None, **kwargs: Any):
        super().__init__(ctrl_cost_weight=0.05, **kwargs)
        utils.EzPickle.__init__(self, task=task, **kwargs)
        self.observation_space = Box(-np.inf, np.inf, shape=(20,), dtype=np.float64)
        self._init_task(task)

    def _apply_task(self) -> None:
        self._goal_velocity = self._task

    def _get_obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos[1:], self.data.qvel, self.data.body("torso").xpos])

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)  # costs in float64, not the float32 of the space
        x_before = self.data.qpos[0]
        self.do_simulation(action, self.frame_skip)
        velocity = (self.data.qpos[0] - x_before) / self.dt
        terms = {
            "reward_forward": -abs(velocity - self._goal_velocity),
            "reward_ctrl": -self.control_cost(action),
        }
        return self._finish(terms, {"x_position": self.data.qpos[0], "x_velocity": velocity,
                                    "velocity": velocity, "goal_velocity": self._goal_velocity})


class _AntTaskEnv(TaskEnvMixin, AntEnv):
    """Ant-v5 with the torso's xy velocity (torso body position before/after, over dt) in ``step``."""

    def _torso_step(self, action) -> tuple[np.ndarray, np.ndarray]:
        xy_before = self.data.body("torso").xpos[:2].copy()
        self.do_simulation(action, self.frame_skip)  # gymnasium v5 runs mj_rnePostConstraint: cfrc_ext is set
        xy_after = self.data.body("torso").xpos[:2].copy()
        return xy_after, (xy_after - xy_before) / self.dt


class AntDirEnv(_AntTaskEnv):
    """Ant-v5 walking in direction g (radians), standard 105-d observation.

    Reward v_xy . (cos g, sin g) - 0.5*sum(a^2) - 5e-4*sum(clip(cfrc_ext, -1, 1)^2) + 1;
    terminates when the torso z leaves [0.2, 1.0].
    """

    distribution = "AntDir"

    def __init__(self, task: Any = None, **kwargs: Any):
        super().__init__(ctrl_cost_weight=0.5, contact_cost_weight=5e-4, healthy_z_range=(0.2, 1.0), **kwargs)
        utils.EzPickle.__init__(self, task=task, **kwargs)
        self._init_task(task)

    def _apply_task(self) -> None:
        self._direction = _unit(self._task)

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)  # costs in float64, not the float32 of the space
        _, xy_velocity = self._torso_step(action)
        terms = {
            "reward_forward": float(xy_velocity @ self._direction),
            "reward_ctrl": -self.control_cost(action),
            "reward_contact": -self.contact_cost,
            "reward_survive": 1.0,
        }
        return self._finish(terms, self._planar_info(xy_velocity), not self.is_healthy)


class AntGoalEnv(_AntTaskEnv):
    """Ant-v5 walking to goal g = (x, y); 107-d observation with the full qpos (x, y included).

    Reward -L1(xy_torso_after - g) - 0.1*sum(a^2) - 5e-4*sum(clip(cfrc_ext, -1, 1)^2), no survive bonus;
    never terminates.
    """

    distribution = "AntGoal"

    def __init__(self, task: Any = None, **kwargs: Any):
        super().__init__(ctrl_cost_weight=0.1, contact_cost_weight=5e-4, terminate_when_unhealthy=False,
                         exclude_current_positions_from_observation=False, **kwargs)
        utils.EzPickle.__init__(self, task=task, **kwargs)
        self._init_task(task)

    def _apply_task(self) -> None:
        self._goal = np.array(self._task)

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)  # costs in float64, not the float32 of the space
        xy_after, xy_velocity = self._torso_step(action)
        goal_distance = float(np.abs(xy_after - self._goal).sum())
        terms = {
            "reward_goal": -goal_distance,
            "reward_ctrl": -self.control_cost(action),
            "reward_contact": -self.contact_cost,
        }
        return self._finish(terms, {**self._planar_info(xy_velocity), "goal_distance": goal_distance})


class HumanoidDirEnv(TaskEnvMixin, HumanoidEnv):
    """Humanoid-v5 walking in direction g (radians), standard 348-d observation, actions in [-0.4, 0.4].

    Reward w * v_xy . (cos g, sin g) - 0.1*sum(ctrl^2) - min(5e-7*sum(cfrc_ext^2), 10) + 5, w = 0.25 here
    (the original task, too easy per the paper's appendix G) and 1.25 for HumanoidDir-M; terminates when
    qpos[2] (torso z) leaves [1, 2]. The position is the mass-weighted centre of all bodies and, as in
    gym's Humanoid-v2 and the paper, its displacement is divided by model.opt.timestep (0.003 s), NOT by
    dt = frame_skip * timestep (0.015 s): the velocity (also ``x_velocity``/``y_velocity`` in ``info``) is
    5x the physical one, which the paper's returns depend on (SPEC.md).
    """

    distribution = "HumanoidDir"
    forward_weight = 0.25

    def __init__(self, task: Any = None, **kwargs: Any):
        super().__init__(ctrl_cost_weight=0.1, contact_cost_weight=5e-7, contact_cost_range=(-np.inf, 10.0),
                         healthy_z_range=(1.0, 2.0), **kwargs)
        utils.EzPickle.__init__(self, task=task, **kwargs)
        self._init_task(task)

    def _apply_task(self) -> None:
        self._direction = _unit(self._task)

    def _mass_centre(self) -> np.ndarray:
        mass = self.model.body_mass
        return (mass @ self.data.xipos / mass.sum())[:2]

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)  # costs in float64, not the float32 of the space
        xy_before = self._mass_centre()
        self.do_simulation(action, self.frame_skip)
        xy_velocity = (self._mass_centre() - xy_before) / self.model.opt.timestep
        terms = {
            "reward_forward": self.forward_weight * float(xy_velocity @ self._direction),
            "reward_ctrl": -self.control_cost(action),
            "reward_contact": -float(self.contact_cost),
            "reward_survive": 5.0,
        }
        return self._finish(terms, self._planar_info(xy_velocity), not self.is_healthy)


class HumanoidDirMEnv(HumanoidDirEnv):
    """HumanoidDir-M: HumanoidDir with the velocity weight 1.25 (the paper's modified, harder variant)."""

    distribution = "HumanoidDir-M"
    forward_weight = 1.25


class WalkerParamEnv(TaskEnvMixin, Walker2dEnv):
    """Walker2d-v5 whose dynamics are the task: absolute body_mass, body_inertia, dof_damping, geom_friction.

    Observation qpos[1:], clip(qvel, -10, 10) (17-d); reset noise U(-0.005, 0.005); reward
    (qpos[0]_after - qpos[0]_before)/dt + 1 - 1e-3*sum(a^2); terminates unless 0.8 < qpos[1] < 2 and
    |qpos[2]| < 1. ``task=None`` is the model's own parameters. After writing the arrays ``set_task`` calls
    ``mujoco.mj_setConst`` so the derived model constants (subtree masses, inverse weights used by the
    constraint solver) match them, as compiling an XML with those values would; the joint state is kept.
    """

    distribution = "WalkerParam"

    def __init__(self, task: Any = None, **kwargs: Any):
        super().__init__(**kwargs)
        utils.EzPickle.__init__(self, task=task, **kwargs)
        self._init_task(task)

    def _init_task(self, task: Any) -> None:
        self.set_task({key: value.tolist() for key, value in walker_defaults().items()} if task is None else task)

    def _apply_task(self) -> None:
        for key, value in self._task.items():
            target = getattr(self.model, key)
            target[:] = np.reshape(value, target.shape)
        qpos, qvel = self.data.qpos.copy(), self.data.qvel.copy()
        mujoco.mj_setConst(self.model, self.data)
        self.set_state(qpos, qvel)

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)  # costs in float64, not the float32 of the space
        x_before = self.data.qpos[0]
        self.do_simulation(action, self.frame_skip)
        x_velocity = (self.data.qpos[0] - x_before) / self.dt
        terms = {
            "reward_forward": x_velocity,
            "reward_ctrl": -self.control_cost(action),
            "reward_survive": 1.0,
        }
        return self._finish(terms, {"x_position": self.data.qpos[0], "x_velocity": x_velocity},
                            not self.is_healthy)
