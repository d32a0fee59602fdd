"""Stage 0's checkpoint inside a Ray task: env state, the group checkpoint, and a stopped
collection that resumes to the files of an uninterrupted one."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from mtbrl.algos.online import ReplayBuffer
from mtbrl.algos.sac import SAC
from mtbrl.config import SACConfig
from mtbrl.data import read_metadata, read_task_batch
from mtbrl.envs import DISTRIBUTIONS, make_env, task_set
from mtbrl.envs.state import env_state, restore_env_state


def _run(env, actions):
    out = [env.step(a) for a in actions]
    return out, env.reset()[0]


@pytest.mark.parametrize("name", [n for n in DISTRIBUTIONS if n != "HumanoidDir"])
def test_env_state_restores_mid_episode_bit_for_bit(name):
    """Across a truncation and the reset after it: observations, rewards, flags, resets and the
    action space's samples equal those of the env the state was taken from."""
    task = task_set(name, "train")[0]
    env = make_env(name, task=task, horizon=12, seed=3)
    for _ in range(7):  # mid-episode, after contacts and motion
        env.step(env.action_space.sample())
    state = env_state(env)
    actions = [env.action_space.sample() for _ in range(9)]  # crosses the horizon at step 12
    original, reset_obs = _run(env, actions)
    assert any(truncated for *_, truncated, _ in original)

    other = make_env(name, task=task, horizon=12, seed=99)
    other.step(other.action_space.sample())
    restore_env_state(other, state)
    assert all(np.array_equal(a, b) for a, b in zip(actions, [other.action_space.sample() for _ in range(9)]))
    restore_env_state(other, state)
    replay, reset_other = _run(other, actions)
    for (o1, r1, te1, tr1, _), (o2, r2, te2, tr2, _) in zip(original, replay):
        assert np.array_equal(o1, o2) and r1 == r2 and te1 == te2 and tr1 == tr2
    assert np.array_equal(reset_obs, reset_other)


def _tiny_sac(members=2):
    cfg = SACConfig(policy_hidden=(8,), q_hidden=(8,), batch_size=4)
    return SAC(3, 2, 1.0, cfg, members=members)


def test_group_checkpoint_round_trip_and_foreign_key(tmp_path):
    from mtbrl.pipeline.collect_state import GroupCheckpoint

    agent, buffers = _tiny_sac(), [ReplayBuffer(50, 3, 2) for _ in range(2)]
    checkpoint = GroupCheckpoint(tmp_path / "g", {"k": 1})
    for step in range(30):
        for m, b in enumerate(buffers):
            b.add(task_index=m, episode=0, step=step, obs=np.full(3, step + m), action=np.zeros(2),
                  reward=float(step * (m + 1)), next_obs=np.zeros(3), terminal=False, truncated=False)
        if step in (9, 29):  # two saves: the second writes rows 10..29 only
            checkpoint.save(agent, buffers, {"t": step + 1}, elapsed_s=float(step))
    assert sorted(p.name for p in (tmp_path / "g").glob("rows_*")) == [
        "rows_000000000-000000010.npz", "rows_000000010-000000030.npz"]

    fresh, restored_buffers = _tiny_sac(), [ReplayBuffer(50, 3, 2) for _ in range(2)]
    got = GroupCheckpoint(tmp_path / "g", {"k": 1}).restore(fresh, restored_buffers)
    assert got == {"loop": {"t": 30}, "elapsed_s": 29.0}
    for a, b in zip(buffers, restored_buffers):
        assert b.size == 30 and all(np.array_equal(a.arrays()[c], b.arrays()[c]) for c in a.columns)
    for a, b in zip(agent.policy.parameters(), fresh.policy.parameters()):
        assert torch.equal(a, b)

    other = [ReplayBuffer(50, 3, 2) for _ in range(2)]
    assert GroupCheckpoint(tmp_path / "g", {"k": 2}).restore(_tiny_sac(), other) is None
    assert all(b.size == 0 for b in other) and not (tmp_path / "g").exists()


def test_stopped_collection_resumes_to_the_files_of_an_uninterrupted_one(tiny_data, tiny_cfg,
                                                                          tmp_path, monkeypatch):
    """Stop task 1's SAC right after its second checkpoint (step 300 of 600, after the random
    phase), run it again: it goes on from step 300 and writes the file the uninterrupted Ray
    collection (`tiny_data`, no checkpoint) wrote, bit for bit, and removes its checkpoint."""
    from mtbrl.pipeline import collect, collect_state
    from mtbrl.pipeline.collect import collector_settings, collection_dir, task_file, task_seed

    src, _ = tiny_data
    cfg = dataclasses.replace(tiny_cfg.collect, checkpoint_every=150)
    assert collector_settings(cfg) == collector_settings(tiny_cfg.collect)  # same data key
    assert collection_dir(tmp_path, dataclasses.replace(tiny_cfg, collect=cfg)) == \
        collection_dir(tmp_path, tiny_cfg)
    task = task_set("HalfCheetahVel", "train")[1]
    args = ("HalfCheetahVel", [1], [task], cfg, [task_seed(tiny_cfg.data_seed, 1)],
            [task_file(tmp_path, 1)])
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the Ray task that made `tiny_data` (one CPU)
    try:
        save, saves = collect_state.GroupCheckpoint.save, []

        def save_then_stop(self, *a, **k):
            save(self, *a, **k)
            saves.append(self.rows)
            if len(saves) == 2:
                raise KeyboardInterrupt("stopped")

        monkeypatch.setattr(collect_state.GroupCheckpoint, "save", save_then_stop)
        with pytest.raises(KeyboardInterrupt):
            collect.collect_tasks(*args, env_cfg=tiny_cfg.env)
        assert saves == [150, 300] and not task_file(tmp_path, 1).exists()
        monkeypatch.setattr(collect_state.GroupCheckpoint, "save", save)

        restore, resumed = collect_state.GroupCheckpoint.restore, []

        def spy(self, *a):
            got = restore(self, *a)
            resumed.append(got and got["loop"]["t"])
            return got

        monkeypatch.setattr(collect_state.GroupCheckpoint, "restore", spy)
        collect.collect_tasks(*args, env_cfg=tiny_cfg.env)
    finally:
        torch.set_num_threads(threads)
    assert resumed == [300]
    assert not (tmp_path / ".partial").exists()
    made, reference = read_metadata(task_file(tmp_path, 1)), read_metadata(src / "task_01.parquet")
    assert made["content_sha256"] == reference["content_sha256"]
    for key in ("episode_returns", "final_return", "sac_return_curve", "episode_info_means"):
        assert made[key] == reference[key], key
    read_task_batch(task_file(tmp_path, 1), "HalfCheetahVel", verify_hash=True)
