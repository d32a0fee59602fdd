"""mtbrl.envs against SPEC.md's "Task distributions" and "Fidelity": spaces, horizons, seeding, rewards,
terminations, tasks, and the official runs' physics (action normalisation, contact forces, WalkerParam's
control interval, HalfCheetah's model).

Rewards are recomputed here from the raw MuJoCo state (qpos, xpos, xipos, body_mass, cfrc_ext, ctrl) and
the action, without using any of mtbrl.envs' reward code.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import os
import warnings

import gymnasium
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mtbrl.envs
from mtbrl.envs import (DISTRIBUTIONS, check_task, describe_distributions, get_distribution, make_env,
                        sample_tasks, task_set)
from mtbrl.errors import TaskError

NAMES = ["HalfCheetahVel", "AntDir", "AntGoal", "WalkerParam", "HumanoidDir-M", "HumanoidDir", "UmazeGoal-M"]
DIMS = {"HalfCheetahVel": (20, 6), "AntDir": (105, 8), "AntGoal": (107, 8), "WalkerParam": (17, 6),
        "HumanoidDir-M": (348, 17), "HumanoidDir": (348, 17), "UmazeGoal-M": (4, 2)}
COUNTS = {"HalfCheetahVel": (10, 8, 8), "AntDir": (10, 8, 8), "AntGoal": (10, 8, 8), "WalkerParam": (30, 8, 8),
          "HumanoidDir-M": (10, 8, 8), "HumanoidDir": (10, 8, 8), "UmazeGoal-M": (10, 10, 0)}


def close(actual, expected):
    np.testing.assert_allclose(actual, expected, rtol=1e-10, atol=1e-12)


def reward_terms_sum(reward, info):
    close(sum(v for k, v in info.items() if k.startswith("reward_")), reward)


def settle(env, steps):
    """Step with zero actions so that the body rests on the ground (contact forces present)."""
    for _ in range(steps):
        env.step(np.zeros(env.action_space.shape, dtype=np.float32))


def set_qpos(env, contacts=True, **entries):
    """Set qpos entries ``q<i>=value``; without ``contacts`` MuJoCo ignores contacts from then on, so a body
    placed below the floor stays there for the next step (the termination rule alone is tested)."""
    u = env.unwrapped
    if not contacts:
        u.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    qpos = u.data.qpos.copy()
    for index, value in entries.items():
        qpos[int(index[1:])] = value
    u.set_state(qpos, u.data.qvel.copy())


# --- registry, spaces, gymnasium conformance ----------------------------------------------------------------

def test_registry_names_and_fields():
    assert list(DISTRIBUTIONS) == NAMES
    spec = get_distribution("HalfCheetahVel")
    assert (spec.env_id, spec.horizon, spec.differs_in, spec.max_action) == (
        "mtbrl/HalfCheetahVel-v0", 1000, "reward", 1.0)
    assert [n for n, s in DISTRIBUTIONS.items() if s.differs_in == "dynamics"] == ["WalkerParam"]
    # every learner acts in [-1, 1]; the humanoids' own control range is +-0.4
    assert {s.max_action for s in DISTRIBUTIONS.values()} == {1.0}
    assert {n: s.ctrl_range for n, s in DISTRIBUTIONS.items() if s.ctrl_range != 1.0} == {
        "HumanoidDir-M": 0.4, "HumanoidDir": 0.4}
    assert get_distribution("UmazeGoal-M").splits == ("train", "test")
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.horizon = 5  # type: ignore[misc]


@pytest.mark.parametrize("name", NAMES)
def test_spaces_and_env_checker(name):
    spec = get_distribution(name)
    env = make_env(name, seed=0)
    assert (spec.obs_dim, spec.act_dim) == DIMS[name]
    assert env.observation_space.shape == (spec.obs_dim,) and env.observation_space.dtype == np.float64
    assert env.action_space.shape == (spec.act_dim,)
    np.testing.assert_array_equal(env.action_space.high, np.float32(1.0))  # normalised for every learner
    np.testing.assert_array_equal(env.action_space.low, np.float32(-1.0))
    np.testing.assert_array_equal(env.unwrapped.action_space.high, np.float32(spec.ctrl_range))
    np.testing.assert_array_equal(env.unwrapped.action_space.low, np.float32(-spec.ctrl_range))
    obs, _ = env.reset(seed=1)
    assert obs.shape == (spec.obs_dim,) and obs.dtype == np.float64
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    # gymnasium's own MuJoCo envs give these two (unbounded observation Box); nothing else is allowed
    assert [str(w.message) for w in caught if "infinity" not in str(w.message)] == []


@pytest.mark.parametrize("name", NAMES)
def test_horizon_truncates(name):
    env = make_env(name, horizon=5, seed=0)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    flags = [env.step(action)[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]
    assert make_env(name).spec.max_episode_steps == get_distribution(name).horizon
    assert make_env(name, horizon=np.int64(3)).spec.max_episode_steps == 3
    with pytest.raises(TaskError, match="horizon must be a positive integer, got 0"):
        make_env(name, horizon=0)


@pytest.mark.parametrize("name", NAMES)
def test_seeded_resets_repeat(name):
    env = make_env(name)
    first, _ = env.reset(seed=7)
    again, _ = env.reset(seed=7)
    other, _ = env.reset(seed=8)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)
    a, b = make_env(name, seed=3), make_env(name, seed=3)
    action = a.action_space.sample()
    assert np.array_equal(action, b.action_space.sample())
    np.testing.assert_array_equal(a.step(action)[0], b.step(action)[0])


def test_gymnasium_make_and_idempotent_registration():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        importlib.reload(mtbrl.envs)
    env = gymnasium.make("mtbrl/AntDir-v0", task=1.2)
    assert env.unwrapped.task == 1.2 and env.spec.max_episode_steps == 200
    env.unwrapped.set_task(0.5)
    assert env.unwrapped.task == 0.5
    assert make_env("AntDir").unwrapped.task == task_set("AntDir", "train")[0]


# --- rewards, recomputed from the MuJoCo state -------------------------------------------------------------

def test_half_cheetah_vel_reward_and_obs():
    goal = task_set("HalfCheetahVel", "train")[2]
    env = make_env("HalfCheetahVel", task=goal, seed=0)
    u, action = env.unwrapped, np.linspace(-0.9, 0.9, 6).astype(np.float32)
    settle(env, 3)
    x_before = u.data.qpos[0].copy()
    obs, reward, terminated, _, info = env.step(action)
    dt = u.frame_skip * u.model.opt.timestep
    velocity = (u.data.qpos[0] - x_before) / dt
    close(reward, -abs(velocity - goal) - 0.05 * np.sum(np.square(action, dtype=np.float64)))
    close([info["velocity"], info["x_velocity"], info["goal_velocity"]], [velocity, velocity, goal])
    reward_terms_sum(reward, info)
    close(obs, np.concatenate([u.data.qpos[1:], u.data.qvel, u.data.xpos[u.model.body("torso").id]]))
    assert not terminated


def ant_contact_cost(data):
    return 5e-4 * np.sum(np.square(np.clip(data.cfrc_ext, -1.0, 1.0)))


def check_contact_forces(u, obs_block, info, contact_forces):
    """``zero``: cfrc_ext never computed (all 0, as mujoco-py 2.0 had it), so no contact cost and a zero
    contact block in the observation; ``live``: the body rests on the ground, forces and cost present."""
    if contact_forces == "zero":
        assert not np.any(u.data.cfrc_ext) and not np.any(obs_block) and info["reward_contact"] == 0
    else:
        assert np.abs(u.data.cfrc_ext).sum() > 0 and info["reward_contact"] < 0
        close(obs_block, u.data.cfrc_ext[1:].ravel() if u.distribution.startswith("Humanoid")
              else np.clip(u.data.cfrc_ext[1:], -1, 1).ravel())


@pytest.mark.parametrize("contact_forces", ["zero", "live"])
def test_ant_dir_reward(contact_forces):
    angle = task_set("AntDir", "train")[0]
    env = make_env("AntDir", task=angle, seed=0, contact_forces=contact_forces)
    u, action = env.unwrapped, np.full(8, 0.3, dtype=np.float32)
    settle(env, 25)
    torso = u.model.body("torso").id
    xy_before = u.data.xpos[torso, :2].copy()
    obs, reward, terminated, _, info = env.step(action)
    check_contact_forces(u, obs[27:], info, contact_forces)
    velocity = (u.data.xpos[torso, :2] - xy_before) / (u.frame_skip * u.model.opt.timestep)
    expected = (velocity @ [math.cos(angle), math.sin(angle)] - 0.5 * np.sum(np.square(action, dtype=np.float64))
                - ant_contact_cost(u.data) + 1.0)
    close(reward, expected)
    reward_terms_sum(reward, info)
    close(obs[:27], np.concatenate([u.data.qpos[2:], u.data.qvel]))
    assert not terminated


@pytest.mark.parametrize("contact_forces", ["zero", "live"])
def test_ant_goal_reward(contact_forces):
    goal = task_set("AntGoal", "test")[1]
    env = make_env("AntGoal", task=goal, seed=0, contact_forces=contact_forces)
    u, action = env.unwrapped, np.full(8, -0.4, dtype=np.float32)
    settle(env, 25)
    obs, reward, terminated, _, info = env.step(action)
    check_contact_forces(u, obs[29:], info, contact_forces)
    xy = u.data.xpos[u.model.body("torso").id, :2]
    distance = np.abs(xy - goal).sum()
    close(reward, -distance - 0.1 * np.sum(np.square(action, dtype=np.float64)) - ant_contact_cost(u.data))
    close(info["goal_distance"], distance)
    reward_terms_sum(reward, info)
    close(obs[:29], np.concatenate([u.data.qpos, u.data.qvel]))  # x, y included
    assert not terminated


def test_contact_forces_option_is_checked_and_zero_by_default():
    with pytest.raises(TaskError, match="contact_forces must be one of zero, live, got 'on'"):
        make_env("AntDir", contact_forces="on")
    env = make_env("AntDir", seed=0)
    settle(env, 25)
    assert not np.any(env.unwrapped.data.cfrc_ext)
    assert make_env("HalfCheetahVel", contact_forces="live").unwrapped.task == task_set("HalfCheetahVel", "train")[0]


@pytest.mark.parametrize("name", ["AntDir", "HumanoidDir-M"])
def test_contact_forces_change_only_the_contact_terms(name):
    """zero and live step the same physics: the same states and observations outside the contact block,
    rewards apart by the contact cost alone."""
    zero, live = make_env(name, seed=0, contact_forces="zero"), make_env(name, seed=0, contact_forces="live")
    rng = np.random.default_rng(0)
    for _ in range(30):
        action = rng.uniform(-1, 1, zero.action_space.shape).astype(np.float32)
        (oz, rz, tz, _, iz), (ol, rl, tl, _, il) = zero.step(action), live.step(action)
        np.testing.assert_array_equal(oz[:-78], ol[:-78])
        np.testing.assert_array_equal(zero.unwrapped.data.qpos, live.unwrapped.data.qpos)
        close(rl - il["reward_contact"], rz)
        assert tz == tl and iz["reward_contact"] == 0
        if tz:
            break


@pytest.mark.parametrize("contact_forces", ["zero", "live"])
@pytest.mark.parametrize(("name", "weight"), [("HumanoidDir-M", 1.25), ("HumanoidDir", 0.25)])
def test_humanoid_dir_reward_uses_timestep_not_dt(name, weight, contact_forces):
    angle = task_set(name, "train")[3]
    env = make_env(name, task=angle, seed=0, contact_forces=contact_forces)
    u = env.unwrapped
    action = np.random.default_rng(0).uniform(-1.0, 1.0, 17).astype(np.float32)  # normalised
    settle(env, 12)

    def centre():
        mass = u.model.body_mass
        return (mass[:, None] * u.data.xipos).sum(axis=0)[:2] / mass.sum()

    before = centre()
    obs, reward, terminated, _, info = env.step(action)
    timestep = u.model.opt.timestep
    assert timestep == 0.003 and math.isclose(u.frame_skip * timestep, 0.015)
    velocity = (centre() - before) / timestep  # gym Humanoid-v2's convention: 5x the physical velocity
    check_contact_forces(u, obs[-78:], info, contact_forces)
    contact = min(5e-7 * np.sum(np.square(u.data.cfrc_ext)), 10.0)
    ctrl = u.data.ctrl  # the raw control the model got: the action rescaled to +-0.4
    np.testing.assert_allclose(ctrl, 0.4 * action, rtol=1e-6)
    expected = (weight * velocity @ [math.cos(angle), math.sin(angle)]
                - 0.1 * np.sum(np.square(ctrl)) - contact + 5.0)
    close(reward, expected)
    close([info["x_velocity"], info["y_velocity"]], velocity)
    reward_terms_sum(reward, info)
    assert not terminated


@pytest.mark.parametrize("contact_forces", ["zero", "live"])
def test_humanoid_actions_are_normalised_and_rewarded_on_the_raw_control(contact_forces):
    """make_env's Humanoid acts in [-1, 1]; a step gives the reward (and next observation) that the raw
    env, whose actions are the model's controls in [-0.4, 0.4], gives for the rescaled action 0.4 * a."""
    name, angle = "HumanoidDir-M", task_set("HumanoidDir-M", "train")[1]
    env = make_env(name, task=angle, contact_forces=contact_forces)
    raw = gymnasium.make(get_distribution(name).env_id, task=angle, contact_forces=contact_forces)
    np.testing.assert_array_equal(env.action_space.low, -1.0)
    np.testing.assert_array_equal(env.action_space.high, 1.0)
    np.testing.assert_array_equal(raw.action_space.high, np.float32(0.4))
    np.testing.assert_array_equal(env.reset(seed=5)[0], raw.reset(seed=5)[0])
    rng = np.random.default_rng(1)
    for _ in range(10):
        action = rng.uniform(-1.0, 1.0, 17).astype(np.float32)
        obs, reward, *_ = env.step(action)
        raw_obs, raw_reward, *_ = raw.step(0.4 * action.astype(np.float64))
        np.testing.assert_allclose(reward, raw_reward, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(obs, raw_obs, rtol=1e-5, atol=1e-6)
    env.reset(seed=5)
    env.step(np.ones(17, dtype=np.float32))  # the bounds map onto the control range's bounds
    np.testing.assert_allclose(env.unwrapped.data.ctrl, 0.4, rtol=1e-7)


def test_walker_param_reward_and_obs():
    env = make_env("WalkerParam", task=task_set("WalkerParam", "train")[4], seed=0)
    u, action = env.unwrapped, np.array([0.5, -0.5, 0.2, 0.9, -0.1, 0.3], dtype=np.float32)
    settle(env, 2)
    x_before = u.data.qpos[0].copy()
    obs, reward, terminated, _, info = env.step(action)
    dt = u.frame_skip * u.model.opt.timestep
    close(reward, (u.data.qpos[0] - x_before) / dt + 1.0 - 1e-3 * np.sum(np.square(action, dtype=np.float64)))
    reward_terms_sum(reward, info)
    close(obs, np.concatenate([u.data.qpos[1:], np.clip(u.data.qvel, -10, 10)]))
    assert not terminated


def test_umaze_reward_reset_and_velocity_clip():
    goal = task_set("UmazeGoal-M", "train")[6]
    env = make_env("UmazeGoal-M", task=goal)
    u = env.unwrapped
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        assert np.all(np.abs(obs[:2] - [2.0, 3.0]) <= 0.1)
    obs, reward, terminated, _, info = env.step(np.array([0.7, -0.2], dtype=np.float32))
    close(obs, np.concatenate([u.data.qpos, u.data.qvel]))
    close(reward, math.exp(-np.linalg.norm(u.data.qpos - goal)))
    close(info["distance"], np.linalg.norm(u.data.qpos - goal))
    reward_terms_sum(reward, info)
    assert not terminated and (u.model.opt.timestep, u.frame_skip, *u.model.opt.gravity) == (0.01, 1, 0, 0, 0)
    # qvel is clipped to +-5 before the step: (9, -7) gives the same next state as (5, -5), (4, -4) does not
    results = []
    for qvel in ([9.0, -7.0], [5.0, -5.0], [4.0, -4.0]):
        env.reset(seed=0)
        u.set_state(np.array([1.8, 2.8]), np.array(qvel))
        results.append(env.step(np.zeros(2, dtype=np.float32))[0])
    np.testing.assert_array_equal(results[0], results[1])
    assert not np.array_equal(results[1], results[2])


def test_umaze_walls_stop_the_point():
    env = make_env("UmazeGoal-M", seed=0)
    for _ in range(200):
        obs = env.step(np.array([1.0, 0.0], dtype=np.float32))[0]
    # the wall row 4 has its face at world x = 4.5, i.e. x = 3.3 in observation coordinates; radius 0.1
    assert 3.15 < obs[0] < 3.21


# --- terminations ------------------------------------------------------------------------------------------

@pytest.mark.parametrize(("name", "entries", "terminates"), [
    ("AntDir", {"q2": 0.1, "contacts": False}, True), ("AntDir", {"q2": 1.3}, True), ("AntDir", {"q2": 0.9}, False),
    ("AntGoal", {"q2": 0.1, "contacts": False}, False), ("AntGoal", {"q2": 1.3}, False),
    ("HumanoidDir-M", {"q2": 0.7, "contacts": False}, True), ("HumanoidDir", {"q2": 2.5}, True),
    ("WalkerParam", {"q2": 1.2}, True), ("WalkerParam", {"q2": -1.2}, True), ("WalkerParam", {"q1": 2.5}, True),
    ("WalkerParam", {"q1": 0.5, "contacts": False}, True),
    ("HalfCheetahVel", {"q2": math.pi}, False), ("UmazeGoal-M", {"q0": 100.0}, False),
])
def test_termination(name, entries, terminates):
    env = make_env(name, seed=0)
    assert not env.step(np.zeros(env.action_space.shape, dtype=np.float32))[2]
    set_qpos(env, **entries)
    assert env.step(np.zeros(env.action_space.shape, dtype=np.float32))[2] is terminates


# --- WalkerParam dynamics ----------------------------------------------------------------------------------

def next_state(env, action):
    env.reset(seed=0)
    return env.step(action)[0]


def test_walker_param_tasks_change_dynamics_and_restore():
    a, b = task_set("WalkerParam", "train")[:2]
    action = np.full(6, 0.5, dtype=np.float32)
    env = make_env("WalkerParam", task=a)
    u = env.unwrapped
    for key, value in a.items():
        np.testing.assert_array_equal(getattr(u.model, key), np.reshape(value, getattr(u.model, key).shape))
    after_a = next_state(env, action)
    u.set_task(b)
    after_b = next_state(env, action)
    assert np.abs(after_a - after_b).max() > 1e-3
    u.set_task(a)
    np.testing.assert_array_equal(next_state(env, action), after_a)
    np.testing.assert_array_equal(next_state(make_env("WalkerParam", task=b), action), after_b)


def test_walker_param_runs_at_the_official_control_interval():
    """The official walker model (timestep 0.004) with frame skip 4: dt = 0.016 s (gymnasium's: 0.008)."""
    env = make_env("WalkerParam", task=task_set("WalkerParam", "train")[0], seed=0)
    u = env.unwrapped
    assert u.dt == 0.016 and (u.model.opt.timestep, u.frame_skip) == (0.004, 4)
    assert u.metadata["render_fps"] == 62
    u.set_task(task_set("WalkerParam", "test")[0])  # a new task keeps the timestep
    assert u.dt == 0.016


def test_walker_param_default_task_is_the_model_default():
    walker = gymnasium.make("Walker2d-v5")
    walker.unwrapped.model.opt.timestep = 0.004  # the official timestep, as WalkerParam's
    reference = walker.unwrapped.model
    env = make_env("WalkerParam")
    task = env.unwrapped.task
    assert sorted(task) == ["body_inertia", "body_mass", "dof_damping", "geom_friction"]
    for key, value in task.items():
        np.testing.assert_array_equal(np.reshape(value, getattr(reference, key).shape), getattr(reference, key))
    action = np.full(6, -0.3, dtype=np.float32)  # same dynamics as gymnasium's own Walker2d-v5 at dt 0.016
    np.testing.assert_array_equal(next_state(env, action), next_state(walker, action))
    task["body_mass"][1][0] = 99.0  # the returned task is a copy
    assert env.unwrapped.task["body_mass"][1][0] != 99.0
    env.unwrapped.set_task(task_set("WalkerParam", "test")[0])
    assert env.unwrapped.task == task_set("WalkerParam", "test")[0]


# --- HalfCheetah's model --------------------------------------------------------------------------------

GYM_HALF_CHEETAH = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", "half_cheetah.xml")


def test_half_cheetah_model_has_no_deprecated_attribute_and_the_same_masses(capfd):
    """assets/half_cheetah.xml: no settotalmass (MuJoCo 3+ prints a deprecation warning for it on every
    load), and a density that gives gymnasium's model's masses and inertias (total 14 kg) to 1e-12."""
    capfd.readouterr()
    env = make_env("HalfCheetahVel")
    printed = capfd.readouterr()
    assert "deprecated" not in printed.out + printed.err and "settotalmass" not in printed.out + printed.err
    model = env.unwrapped.model
    with open(env.unwrapped.fullpath) as f:
        assert "settotalmass" not in f.read().split("-->", 1)[1]  # the header comment names it
    reference = mujoco.MjModel.from_xml_path(GYM_HALF_CHEETAH)
    capfd.readouterr()
    assert math.isclose(model.body_mass.sum(), 14.0, rel_tol=1e-12)
    np.testing.assert_allclose(model.body_mass, reference.body_mass, rtol=1e-12, atol=0)
    np.testing.assert_allclose(model.body_inertia, reference.body_inertia, rtol=1e-12, atol=0)
    for key in ("body_ipos", "body_iquat", "geom_size", "dof_damping", "actuator_gear", "opt.timestep"):
        obj, attr = (model.opt, reference.opt) if key.startswith("opt.") else (model, reference)
        field = key.split(".")[-1]
        np.testing.assert_allclose(getattr(obj, field), getattr(attr, field), rtol=1e-12, atol=1e-15)


def test_half_cheetah_trajectory_is_gymnasiums():
    """The same observations and rewards as on gymnasium's own half_cheetah.xml for fixed actions: a full
    1000-step episode of a periodic gait to 1e-8, and the first 20 steps of random actions to 1e-10 (with
    random actions the cheetah is chaotic: a 1-ulp change of one mass in gymnasium's own model diverges
    as much after ~100 steps)."""
    t = np.arange(1000)[:, None]
    gait = (0.8 * np.sin(0.3 * t + np.arange(6))).astype(np.float32)
    noise = np.random.default_rng(0).uniform(-1, 1, (20, 6)).astype(np.float32)
    for actions, tol in ((gait, 1e-8), (noise, 1e-10)):
        runs = []
        for xml in (None, GYM_HALF_CHEETAH):
            env = make_env("HalfCheetahVel", task=1.2, **({} if xml is None else {"xml_file": xml}))
            env.reset(seed=3)
            steps = [env.step(a) for a in actions]
            runs.append((np.array([s[0] for s in steps]), np.array([s[1] for s in steps])))
        (obs, rewards), (ref_obs, ref_rewards) = runs
        np.testing.assert_allclose(obs, ref_obs, rtol=0, atol=tol)
        np.testing.assert_allclose(rewards, ref_rewards, rtol=0, atol=tol)
        assert not np.array_equal(obs[0], obs[-1])


# --- task validation and task sets -------------------------------------------------------------------------

def test_task_errors():
    with pytest.raises(TaskError, match=r"^unknown distribution 'Foo'; expected one of: AntDir, AntGoal, "):
        get_distribution("Foo")
    for call in (lambda: make_env("Foo"), lambda: task_set("Foo", "train"), lambda: sample_tasks("Foo", 2),
                 lambda: check_task("Foo", 1.0)):
        with pytest.raises(TaskError, match="unknown distribution 'Foo'"):
            call()
    with pytest.raises(TaskError, match=r"^split 'ood' does not exist for UmazeGoal-M; available: train, test$"):
        task_set("UmazeGoal-M", "ood")
    with pytest.raises(TaskError, match=r"split 'val' does not exist for AntDir; available: train, test, ood"):
        task_set("AntDir", "val")
    with pytest.raises(TaskError, match=r"^HalfCheetahVel task must be a single float \(target velocity\), "
                                        r"got array of shape \(2,\)$"):
        make_env("HalfCheetahVel", task=[1.0, 2.0])
    env = make_env("AntGoal")
    with pytest.raises(TaskError, match=r"AntGoal task must be a goal position \[x, y\] of 2 floats, "
                                        r"got array of shape \(3,\)"):
        env.unwrapped.set_task([1.0, 2.0, 3.0])
    with pytest.raises(TaskError, match="AntDir task must be a single float .* got str"):
        check_task("AntDir", "north")
    with pytest.raises(TaskError, match="must be finite"):
        check_task("HumanoidDir", float("nan"))
    with pytest.raises(TaskError, match="UmazeGoal-M has no out-of-distribution tasks"):
        sample_tasks("UmazeGoal-M", 3, seed=0, split="ood")
    with pytest.raises(TaskError, match=r"split 'val' does not exist for AntDir; available: train, test, ood"):
        sample_tasks("AntDir", 3, seed=0, split="val")


def test_walker_param_task_errors():
    task = task_set("WalkerParam", "train")[0]
    with pytest.raises(TaskError, match=r"^WalkerParam task key 'body_mass' must have shape \(8, 1\), got \(7, 1\)$"):
        check_task("WalkerParam", task | {"body_mass": task["body_mass"][:7]})
    with pytest.raises(TaskError, match=r"WalkerParam task is missing key\(s\) dof_damping; expected: body_mass"):
        check_task("WalkerParam", {k: v for k, v in task.items() if k != "dof_damping"})
    with pytest.raises(TaskError, match=r"WalkerParam task has unknown key\(s\) gravity; expected: body_mass"):
        check_task("WalkerParam", task | {"gravity": [0.0]})
    with pytest.raises(TaskError, match="must be non-negative"):
        check_task("WalkerParam", task | {"geom_friction": (-np.asarray(task["geom_friction"])).tolist()})
    with pytest.raises(TaskError, match="WalkerParam task must be a dict"):
        make_env("WalkerParam", task=1.0)


def test_check_task_normalises_to_json_form():
    assert check_task("HalfCheetahVel", np.float32(1.5)) == 1.5
    assert type(check_task("AntDir", np.array(2))) is float
    assert check_task("AntGoal", np.array([1, 2])) == [1.0, 2.0]
    walker = check_task("WalkerParam", {k: np.asarray(v) for k, v in task_set("WalkerParam", "ood")[0].items()})
    assert walker == task_set("WalkerParam", "ood")[0]


@pytest.mark.parametrize("name", NAMES)
def test_task_set_counts(name):
    n_train, n_test, n_ood = COUNTS[name]
    assert (len(task_set(name, "train")), len(task_set(name, "test"))) == (n_train, n_test)
    if n_ood:
        assert len(task_set(name, "ood")) == n_ood
    summary = {d["name"]: d for d in describe_distributions()}[name]
    assert (summary["n_train"], summary["n_test"], summary["n_ood"]) == COUNTS[name]
    assert (summary["obs_dim"], summary["act_dim"]) == DIMS[name]


def test_task_set_contents_in_file_order():
    assert task_set("HalfCheetahVel", "train")[0] == 0.68897533082185
    assert task_set("AntGoal", "train")[0] == [1.590743025860869, 0.9726316072307346]
    walker = task_set("WalkerParam", "train")
    assert all(isinstance(t, dict) for t in walker) and walker[0]["body_mass"][1] == [2.031848481993605]


def in_range(name, tasks, split):
    values = np.asarray(tasks, dtype=np.float64)
    ood = split == "ood"
    low, high = (2 * math.pi / 3, math.pi) if ood else (0.0, 2 * math.pi / 3)
    if name == "HalfCheetahVel":  # the official generator: training goals U(0, 1.5), test goals U(0.5, 1.5)
        low, high = {"train": (0.0, 1.5), "test": (0.5, 1.5), "ood": (1.5, 2.5)}[split]
        return np.all((values >= low) & (values <= high))
    if name == "AntGoal":
        angle, radius = np.arctan2(values[:, 1], values[:, 0]), np.linalg.norm(values, axis=1)
        return np.all((angle >= low) & (angle <= high) & (radius <= 3.0))
    if name == "UmazeGoal-M":
        x, y = values[:, 0], values[:, 1]  # the first half of the goals in one arm, the rest in the other
        return (np.all((x[:3] >= 0.4) & (x[:3] <= 1.2)) and np.all((x[3:] >= 2.4) & (x[3:] <= 3.2))
                and np.all((y >= 1.0) & (y <= 2.0)))
    return np.all((values >= low) & (values <= high))


@pytest.mark.parametrize(("name", "split"), [(n, s) for n in NAMES for s in get_distribution(n).splits])
def test_sample_tasks_deterministic_and_in_range(name, split):
    tasks = sample_tasks(name, n=6, seed=0, split=split)
    assert len(tasks) == 6 and tasks == sample_tasks(name, n=6, seed=0, split=split)
    assert tasks != sample_tasks(name, n=6, seed=1, split=split)
    assert [check_task(name, t) for t in tasks] == tasks and sample_tasks(name, n=0, seed=0) == []
    ood = split == "ood"
    if name != "WalkerParam":
        assert in_range(name, tasks, split)
        return
    defaults = make_env("WalkerParam").unwrapped.task
    for task in tasks:
        for key, default in defaults.items():
            default, value = np.asarray(default), np.asarray(task[key])
            mask = default > 0
            u = np.abs(np.log(value[mask] / default[mask]) / math.log(1.3 if key == "dof_damping" else 1.5))
            np.testing.assert_array_equal(value[~mask], 0.0)
            assert np.all((u >= 2 - 1e-9) & (u <= 3 + 1e-9)) if ood else np.all(u <= 2 + 1e-9)


def test_half_cheetah_vel_training_goals_reach_below_half():
    """The official generator's training goals are U(0, 1.5): a quarter of many fall below 0.5, where test
    goals (U(0.5, 1.5)) never go."""
    train = np.asarray(sample_tasks("HalfCheetahVel", 400, seed=0))
    test = np.asarray(sample_tasks("HalfCheetahVel", 400, seed=0, split="test"))
    assert 0.15 < np.mean(train < 0.5) < 0.35 and train.min() >= 0.0 and train.max() <= 1.5
    assert test.min() >= 0.5


def test_mtbrl_envs_lists_every_distribution(capsys):
    from mtbrl.cli import main

    assert main(["envs"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line.split() for line in lines[2:]}
    assert set(rows) == set(NAMES)
    for name in NAMES:
        obs, act, horizon = map(int, rows[name][1:4])
        assert (obs, act) == DIMS[name] and horizon > 0
        assert tuple(map(int, rows[name][-3:])) == COUNTS[name]
