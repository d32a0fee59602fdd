"""mtbrl.envs against SPEC.md's "Task distributions": spaces, horizons, seeding, rewards, terminations, tasks.

Rewards are recomputed here from the raw MuJoCo state (qpos, xpos, xipos, body_mass, cfrc_ext) and the
action, without using any of mtbrl.envs' reward code.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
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
    assert get_distribution("HumanoidDir-M").max_action == 0.4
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
    np.testing.assert_array_equal(env.action_space.high, np.float32(spec.max_action))
    np.testing.assert_array_equal(env.action_space.low, np.float32(-spec.max_action))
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


def test_ant_dir_reward_with_contact_forces():
    angle = task_set("AntDir", "train")[0]
    env = make_env("AntDir", task=angle, seed=0)
    u, action = env.unwrapped, np.full(8, 0.3, dtype=np.float32)
    settle(env, 25)
    torso = u.model.body("torso").id
    xy_before = u.data.xpos[torso, :2].copy()
    obs, reward, terminated, _, info = env.step(action)
    assert np.abs(u.data.cfrc_ext).sum() > 0 and info["reward_contact"] < 0  # the ant stands on the ground
    velocity = (u.data.xpos[torso, :2] - xy_before) / (u.frame_skip * u.model.opt.timestep)
    expected = (velocity @ [math.cos(angle), math.sin(angle)] - 0.5 * np.sum(np.square(action, dtype=np.float64))
                - ant_contact_cost(u.data) + 1.0)
    close(reward, expected)
    reward_terms_sum(reward, info)
    close(obs[:27], np.concatenate([u.data.qpos[2:], u.data.qvel]))
    assert not terminated


def test_ant_goal_reward():
    goal = task_set("AntGoal", "test")[1]
    env = make_env("AntGoal", task=goal, seed=0)
    u, action = env.unwrapped, np.full(8, -0.4, dtype=np.float32)
    settle(env, 25)
    obs, reward, terminated, _, info = env.step(action)
    xy = u.data.xpos[u.model.body("torso").id, :2]
    distance = np.abs(xy - goal).sum()
    close(reward, -distance - 0.1 * np.sum(np.square(action, dtype=np.float64)) - ant_contact_cost(u.data))
    close(info["goal_distance"], distance)
    assert info["reward_contact"] < 0
    reward_terms_sum(reward, info)
    close(obs[:29], np.concatenate([u.data.qpos, u.data.qvel]))  # x, y included
    assert not terminated


@pytest.mark.parametrize(("name", "weight"), [("HumanoidDir-M", 1.25), ("HumanoidDir", 0.25)])
def test_humanoid_dir_reward_uses_timestep_not_dt(name, weight):
    angle = task_set(name, "train")[3]
    env = make_env(name, task=angle, seed=0)
    u = env.unwrapped
    action = np.random.default_rng(0).uniform(-0.4, 0.4, 17).astype(np.float32)
    settle(env, 12)

    def centre():
        mass = u.model.body_mass
        return (mass[:, None] * u.data.xipos).sum(axis=0)[:2] / mass.sum()

    before = centre()
    _, reward, terminated, _, info = env.step(action)
    timestep = u.model.opt.timestep
    assert timestep == 0.003 and math.isclose(u.frame_skip * timestep, 0.015)
    velocity = (centre() - before) / timestep  # gym Humanoid-v2's convention: 5x the physical velocity
    contact = min(5e-7 * np.sum(np.square(u.data.cfrc_ext)), 10.0)
    assert contact > 0
    expected = (weight * velocity @ [math.cos(angle), math.sin(angle)]
                - 0.1 * np.sum(np.square(action, dtype=np.float64)) - contact + 5.0)
    close(reward, expected)
    close([info["x_velocity"], info["y_velocity"]], velocity)
    reward_terms_sum(reward, info)
    assert not terminated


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


def test_walker_param_default_task_is_the_model_default():
    walker = gymnasium.make("Walker2d-v5")
    reference = walker.unwrapped.model
    env = make_env("WalkerParam")
    task = env.unwrapped.task
    assert sorted(task) == ["body_inertia", "body_mass", "dof_damping", "geom_friction"]
    for key, value in task.items():
        np.testing.assert_array_equal(np.reshape(value, getattr(reference, key).shape), getattr(reference, key))
    action = np.full(6, -0.3, dtype=np.float32)  # same dynamics as gymnasium's own Walker2d-v5
    np.testing.assert_array_equal(next_state(env, action), next_state(walker, action))
    task["body_mass"][1][0] = 99.0  # the returned task is a copy
    assert env.unwrapped.task["body_mass"][1][0] != 99.0
    env.unwrapped.set_task(task_set("WalkerParam", "test")[0])
    assert env.unwrapped.task == task_set("WalkerParam", "test")[0]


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
        sample_tasks("UmazeGoal-M", 3, seed=0, ood=True)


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


def in_range(name, tasks, ood):
    values = np.asarray(tasks, dtype=np.float64)
    low, high = (2 * math.pi / 3, math.pi) if ood else (0.0, 2 * math.pi / 3)
    if name == "HalfCheetahVel":
        return np.all((values >= 1.5) & (values <= 2.5)) if ood else np.all((values >= 0.5) & (values <= 1.5))
    if name == "AntGoal":
        angle, radius = np.arctan2(values[:, 1], values[:, 0]), np.linalg.norm(values, axis=1)
        return np.all((angle >= low) & (angle <= high) & (radius <= 3.0))
    if name == "UmazeGoal-M":
        x, y = values[:, 0], values[:, 1]  # the first half of the goals in one arm, the rest in the other
        return (np.all((x[:3] >= 0.4) & (x[:3] <= 1.2)) and np.all((x[3:] >= 2.4) & (x[3:] <= 3.2))
                and np.all((y >= 1.0) & (y <= 2.0)))
    return np.all((values >= low) & (values <= high))


@pytest.mark.parametrize(("name", "ood"), [(n, o) for n in NAMES for o in (False, True) if n != "UmazeGoal-M" or not o])
def test_sample_tasks_deterministic_and_in_range(name, ood):
    tasks = sample_tasks(name, n=6, seed=0, ood=ood)
    assert len(tasks) == 6 and tasks == sample_tasks(name, n=6, seed=0, ood=ood)
    assert tasks != sample_tasks(name, n=6, seed=1, ood=ood)
    assert [check_task(name, t) for t in tasks] == tasks and sample_tasks(name, n=0, seed=0) == []
    if name != "WalkerParam":
        assert in_range(name, tasks, ood)
        return
    defaults = make_env("WalkerParam").unwrapped.task
    for task in tasks:
        for key, default in defaults.items():
            default, value = np.asarray(default), np.asarray(task[key])
            mask = default > 0
            u = np.abs(np.log(value[mask] / default[mask]) / math.log(1.3 if key == "dof_damping" else 1.5))
            np.testing.assert_array_equal(value[~mask], 0.0)
            assert np.all((u >= 2 - 1e-9) & (u <= 3 + 1e-9)) if ood else np.all(u <= 2 + 1e-9)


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
