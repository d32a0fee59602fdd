"""UmazeGoal-M: D4RL's maze2d-umaze-dense point maze as the official code builds it (SPEC.md).

The model is ``assets/umaze.xml`` (see its header for the maze and the point mass). Observation coordinates
are qpos = world position - (1.2, 1.2): cell (r, c) is centred at (r - 0.2, c - 0.2).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from gymnasium import utils
from gymnasium.envs.mujoco import MujocoEnv
from gymnasium.spaces import Box

from mtbrl.envs.tasks import TaskEnvMixin


class UmazeGoalEnv(TaskEnvMixin, MujocoEnv, utils.EzPickle):
    """Point mass reaching goal g = (x, y) in a U maze.

    timestep 0.01, frame skip 1, motor gear 100, ctrl in [-1, 1] (clamped by MuJoCo's ctrlrange), joint
    damping 1, no gravity; qvel is clipped to +-5 before each step (D4RL). Reset: qpos = (2, 3) + U(-0.1, 0.1),
    qvel = N(0, 0.1). Observation (qpos x, y, qvel x, y); reward exp(-||obs[:2] - g||); never terminates.
    """

    distribution = "UmazeGoal-M"
    metadata = {"render_modes": ["human", "rgb_array", "depth_array", "rgbd_tuple"], "render_fps": 100}

    def __init__(self, task: Any = None, contact_forces: str = "zero", **kwargs: Any):
        self._set_contact_forces(contact_forces)  # no contact terms: accepted, changes nothing
        MujocoEnv.__init__(
            self, os.path.join(os.path.dirname(__file__), "assets", "umaze.xml"), frame_skip=1,
            observation_space=Box(-np.inf, np.inf, shape=(4,), dtype=np.float64),
            default_camera_config={"distance": 7.0, "elevation": -90.0, "lookat": np.array([3.0, 3.0, 0.0])},
            **kwargs,
        )
        utils.EzPickle.__init__(self, task=task, contact_forces=contact_forces, **kwargs)
        self._offset = self.model.body("particle").pos[:2].copy()
        self._init_task(task)

    def _apply_task(self) -> None:
        self._goal = np.array(self._task)
        self.model.site("target_site").pos[:2] = self._goal + self._offset

    def _get_obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos, self.data.qvel])

    def step(self, action):
        self.set_state(self.data.qpos, np.clip(self.data.qvel, -5.0, 5.0))
        self.do_simulation(action, self.frame_skip)
        distance = float(np.linalg.norm(self._get_obs()[:2] - self._goal))
        return self._finish({"reward_goal": float(np.exp(-distance))}, {"distance": distance})

    def reset_model(self) -> np.ndarray:
        qpos = np.array([2.0, 3.0]) + self.np_random.uniform(-0.1, 0.1, size=self.model.nq)
        qvel = self.init_qvel + 0.1 * self.np_random.standard_normal(self.model.nv)
        self.set_state(qpos, qvel)
        return self._get_obs()
