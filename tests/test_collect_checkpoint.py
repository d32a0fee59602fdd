"""Stage 0's checkpoint inside a Ray task: env state, the group checkpoint, and a stopped
collection that resumes to the files of an uninterrupted one."""

from __future__ import annotations

import copy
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


def _group(members=2):
    envs = [make_env("UmazeGoal-M", task=t) for t in task_set("UmazeGoal-M", "train")[:members]]
    cfg = SACConfig(policy_hidden=(8,), q_hidden=(8,), batch_size=4)
    agent = SAC(envs[0].observation_space.shape[0], envs[0].action_space.shape[0], 1.0, cfg,
                members=members)
    buffers = [ReplayBuffer(40, envs[0].observation_space.shape[0], envs[0].action_space.shape[0])
               for _ in envs]
    return envs, agent, buffers


def test_group_checkpoint_round_trip_and_unusable_ones(tmp_path):
    """Two saves of a group of 2 (the second writes only rows 10..19) restore the buffers and the
    agent exactly; a checkpoint of another key, or an unreadable one, is ignored: None, the
    agent and buffers untouched, the folder removed."""
    from mtbrl.algos.online import run_sac
    from mtbrl.pipeline.collect_state import GroupCheckpoint

    envs, agent, buffers = _group()
    checkpoint = GroupCheckpoint(tmp_path / ".partial" / "g", {"k": 1})
    saved_agent = {}

    def save(loop):
        if loop["t"] <= 20:
            checkpoint.save(agent, buffers, loop, elapsed_s=7.0)
            saved_agent.update(copy.deepcopy(agent.state_dict()))

    run_sac(envs, agent, buffers, 30, 5, 1, 4, seeds=[1, 2], checkpoint_every=10, on_checkpoint=save)
    assert sorted(p.name for p in checkpoint.folder.glob("rows_*")) == [
        "rows_000000000-000000010.npz", "rows_000000010-000000020.npz"]

    envs2, fresh, restored_buffers = _group()
    got = GroupCheckpoint(checkpoint.folder, {"k": 1}).restore(fresh, restored_buffers, envs2)
    assert got["loop"]["t"] == 20 and got["elapsed_s"] == 7.0
    for a, b in zip(buffers, restored_buffers):
        assert b.size == 20 and all(np.array_equal(a.arrays(20)[c], b.arrays()[c]) for c in a.columns)
    assert fresh.steps == saved_agent["steps"] > 0
    for a, b in zip(fresh.critic.state_dict().values(), saved_agent["critic"].values()):
        assert torch.equal(a, b)

    envs3, other, other_buffers = _group()
    untouched = [p.clone() for p in other.policy.parameters()]
    assert GroupCheckpoint(checkpoint.folder, {"k": 2}).restore(other, other_buffers, envs3) is None
    assert all(b.size == 0 for b in other_buffers) and not checkpoint.folder.exists()
    assert not checkpoint.folder.parent.exists()  # `.partial` goes with its last group
    assert all(torch.equal(a, b) for a, b in zip(untouched, other.policy.parameters()))

    checkpoint.folder.mkdir(parents=True)
    (checkpoint.folder / "state.pt").write_bytes(b"not a checkpoint")
    assert GroupCheckpoint(checkpoint.folder, {"k": 1}).restore(other, other_buffers, envs3) is None
    assert not checkpoint.folder.exists()


def test_the_setting_is_in_no_key():
    """`collect.checkpoint_every` says how often stage 0 saves itself, not what it makes: the
    quickstart preset's collect section hashes as before the setting existed (5397784), and
    another value moves no stage-2 key and no collection folder."""
    from mtbrl.config import load_preset
    from mtbrl.pipeline.collect import collection_dir
    from mtbrl.pipeline.results import STAGE2_SECTIONS

    cfg = load_preset("quickstart", "HalfCheetahVel")
    assert cfg.section_hash("collect") == "8e6080606a861283"
    other = cfg.replace({"collect.checkpoint_every": 123})
    assert other.collect.checkpoint_every == 123
    assert other.section_hash(*STAGE2_SECTIONS) == cfg.section_hash(*STAGE2_SECTIONS)
    assert collection_dir("/w", other) == collection_dir("/w", cfg)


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


def test_a_finished_groups_leftover_checkpoint_is_removed(tiny_data, tiny_cfg, tmp_path):
    """A stop between a group's files and the removal of its checkpoint leaves the folder; the
    next collection finds the files valid, reuses them and removes it."""
    import shutil

    from mtbrl.pipeline.collect import run_collection
    from mtbrl.pipeline.collect_state import group_dir

    src, _ = tiny_data
    out = tmp_path / "data"
    shutil.copytree(src, out)
    leftover = group_dir(out, [1])
    leftover.mkdir(parents=True)
    (leftover / "rows_000000000-000000150.npz").write_bytes(b"rows")
    summaries = run_collection(tiny_cfg, out, show=False)
    assert all(s.get("skipped") for s in summaries)
    assert not (out / ".partial").exists()
