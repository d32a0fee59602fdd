"""The MuJoCo locomotion task distributions on gymnasium's v5 models (SPEC.md, "Task distributions").

Each environment subclasses gymnasium's v5 class (its XML asset, reset noise and observation) and
overrides ``step`` for the task's reward. ``info`` holds every reward term as ``reward_*``; the reward is
their sum. Survive bonuses are constants, paid on every step including a terminating one (SPEC.md's
formulas and the official code; gymnasium's v5 pays them only while healthy).

Where the official runs' physics differed from gymnasium v5 (SPEC.md, "Fidelity"): HalfCheetah loads
``assets/half_cheetah.xml`` (gymnasium's model with a geom density instead of the deprecated settotalmass,
same masses and inertias); WalkerParam steps at dt 0.016 s (timestep 0.004, frame skip 4, as the
official walker2d.xml); Ant and Humanoid take ``contact_forces`` "zero" (the default: cfrc_ext never
computed, as under mujoco-py 2.0, so contact costs and contact observations are 0) or "live" (gymnasium
v5's). Every env accepts ``contact_forces`` (HalfCheetah and Walker2d have no contact terms). The actions
here are in the model's control range; ``make_env`` normalises them to [-1, 1].
"""

from __future__ import annotations

import os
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


HALF_CHEETAH_XML = os.path.join(os.path.dirname(__file__), "assets", "half_cheetah.xml")
WALKER_TIMESTEP = 0.004  # the official walker2d.xml's (gymnasium's walker2d_v5.xml has 0.002)
WALKER_FRAME_SKIP = 4


def _unit(angle: float) -> np.ndarray:
    return np.array([np.cos(angle), np.sin(angle)])


class _ContactForces:
    """``contact_forces="zero"``: the step never calls ``mujoco.mj_rnePostConstraint``, the only place
    that fills ``data.cfrc_ext`` in these models (no force sensors), so it stays 0 from every reset, as it
    did under mujoco-py 2.0 in the official runs: contact cost 0 and the contact block of the observation
    0. ``"live"``: gymnasium v5's step, which computes it after every step."""

    _contact_forces: str

    def _step_mujoco_simulation(self, ctrl, n_frames):
        if self._contact_forces == "live":
            super()._step_mujoco_simulation(ctrl, n_frames)
            return
        self.data.ctrl[:] = ctrl
        mujoco.mj_step(self.model, self.data, nstep=n_frames)


class HalfCheetahVelEnv(TaskEnvMixin, HalfCheetahEnv):
    """HalfCheetah-v5 running at a target velocity g: reward -|v_x - g| - 0.05*sum(a^2), never terminates.

    Observation (20-d, the official code's): qpos[1:], qvel, the torso body position. The model is
    ``assets/half_cheetah.xml`` (gymnasium's, with a density in place of the deprecated settotalmass).
    """

    distribution = "HalfCheetahVel"

    def __init__(self, task: Any = None, contact_forces: str = "zero", xml_file: str = HALF_CHEETAH_XML,
                 **kwargs: Any):
        self._set_contact_forces(contact_forces)  # no contact terms: accepted, changes nothing
        super().__init__(xml_file=xml_file, ctrl_cost_weight=0.05, **kwargs)
        utils.EzPickle.__init__(self, task=task, contact_forces=contact_forces, xml_file=xml_file, **kwargs)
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


class _AntTaskEnv(TaskEnvMixin, _ContactForces, AntEnv):
    """Ant-v5 with the torso's xy velocity (torso body position before/after, over dt) in ``step``."""

    def _torso_step(self, action) -> tuple[np.ndarray, np.ndarray]:
        xy_before = self.data.body("torso").xpos[:2].copy()
        self.do_simulation(action, self.frame_skip)  # cfrc_ext computed only with contact_forces="live"
        xy_after = self.data.body("torso").xpos[:2].copy()
        return xy_after, (xy_after - xy_before) / self.dt


class AntDirEnv(_AntTaskEnv):
    """Ant-v5 walking in direction g (radians), standard 105-d observation.

    Reward v_xy . (cos g, sin g) - 0.5*sum(a^2) - 5e-4*sum(clip(cfrc_ext, -1, 1)^2) + 1 (the contact
    term 0 with ``contact_forces="zero"``); terminates when the torso z leaves [0.2, 1.0].
    """

    distribution = "AntDir"

    def __init__(self, task: Any = None, contact_forces: str = "zero", **kwargs: Any):
        self._set_contact_forces(contact_forces)
        super().__init__(ctrl_cost_weight=0.5, contact_cost_weight=5e-4, healthy_z_range=(0.2, 1.0), **kwargs)
        utils.EzPickle.__init__(self, task=task, contact_forces=contact_forces, **kwargs)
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

    Reward -L1(xy_torso_after - g) - 0.1*sum(a^2) - 5e-4*sum(clip(cfrc_ext, -1, 1)^2) (the contact term 0
    with ``contact_forces="zero"``), no survive bonus; never terminates.
    """

    distribution = "AntGoal"

    def __init__(self, task: Any = None, contact_forces: str = "zero", **kwargs: Any):
        self._set_contact_forces(contact_forces)
        super().__init__(ctrl_cost_weight=0.1, contact_cost_weight=5e-4, terminate_when_unhealthy=False,
                         exclude_current_positions_from_observation=False, **kwargs)
        utils.EzPickle.__init__(self, task=task, contact_forces=contact_forces, **kwargs)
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


class HumanoidDirEnv(TaskEnvMixin, _ContactForces, HumanoidEnv):
    """Humanoid-v5 walking in direction g (radians), standard 348-d observation, actions in [-0.4, 0.4]
    (``make_env`` rescales [-1, 1] to it; the control cost is on these raw controls).

    Reward w * v_xy . (cos g, sin g) - 0.1*sum(ctrl^2) - min(5e-7*sum(cfrc_ext^2), 10) + 5 (the contact
    term, and the cfrc_ext block of the observation, 0 with ``contact_forces="zero"``), w = 0.25 here
    (the original task, too easy per the paper's appendix G) and 1.25 for HumanoidDir-M; terminates when
    qpos[2] (torso z) leaves [1, 2]. The position is the mass-weighted centre of all bodies and, as in
    gym's Humanoid-v2 and the paper, its displacement is divided by model.opt.timestep (0.003 s), NOT by
    dt = frame_skip * timestep (0.015 s): the velocity (also ``x_velocity``/``y_velocity`` in ``info``) is
    5x the physical one, which the paper's returns depend on (SPEC.md).
    """

    distribution = "HumanoidDir"
    forward_weight = 0.25

    def __init__(self, task: Any = None, contact_forces: str = "zero", **kwargs: Any):
        self._set_contact_forces(contact_forces)
        super().__init__(ctrl_cost_weight=0.1, contact_cost_weight=5e-7, contact_cost_range=(-np.inf, 10.0),
                         healthy_z_range=(1.0, 2.0), **kwargs)
        utils.EzPickle.__init__(self, task=task, contact_forces=contact_forces, **kwargs)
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
    The control interval is the official one, dt = 0.016 s: timestep 0.004 (the official walker2d.xml;
    gymnasium's has 0.002), frame skip 4 (rand_param_envs built every model with 4).
    """

    distribution = "WalkerParam"

    def __init__(self, task: Any = None, contact_forces: str = "zero", **kwargs: Any):
        self._set_contact_forces(contact_forces)  # no contact terms: accepted, changes nothing
        super().__init__(frame_skip=WALKER_FRAME_SKIP, **kwargs)
        self.model.opt.timestep = WALKER_TIMESTEP
        self.metadata = {**self.metadata, "render_fps": int(np.round(1.0 / self.dt))}
        utils.EzPickle.__init__(self, task=task, contact_forces=contact_forces, **kwargs)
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
