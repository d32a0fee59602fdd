"""Stage 0 through Ray: files, returns, resumable re-runs; and SAC actually learning."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mtbrl.config import SACConfig
from mtbrl.data import read_metadata, read_task_batch

from learning import SEED, check


def test_collection_writes_two_valid_files_with_returns(tiny_data, tiny_cfg):
    out, summaries = tiny_data
    files = sorted(out.glob("task_*.parquet"))
    assert [f.name for f in files] == ["task_00.parquet", "task_01.parquet"]
    for i, f in enumerate(files):
        arrays, meta = read_task_batch(f, "HalfCheetahVel", verify_hash=True)
        assert len(arrays["obs"]) == tiny_cfg.collect.interactions
        assert meta["task_index"] == i and meta["split"] == "train"
        assert meta["collector"]["algorithm"] == "sac"
        assert len(meta["episode_returns"]) == tiny_cfg.collect.interactions // tiny_cfg.collect.horizon
        assert np.isfinite(meta["final_return"])
        assert np.all(arrays["task_index"] == i)
        # episodes are stored in collection order with step counters
        assert arrays["step"][0] == 0 and arrays["truncated"][tiny_cfg.collect.horizon - 1]
    assert [s["task_index"] for s in summaries] == [0, 1]


def test_truncated_file_is_recollected_and_good_one_kept(tiny_data, tiny_cfg, tmp_path):
    import shutil

    from mtbrl.pipeline.collect import run_collection

    src, _ = tiny_data
    out = tmp_path / "data"
    shutil.copytree(src, out)
    good, bad = out / "task_00.parquet", out / "task_01.parquet"
    good_mtime = good.stat().st_mtime_ns
    data = bad.read_bytes()
    bad.write_bytes(data[: len(data) // 3])
    summaries = run_collection(tiny_cfg, out, show=False)
    assert good.stat().st_mtime_ns == good_mtime, "the valid file was not rewritten"
    assert summaries[0].get("skipped") and not summaries[1].get("skipped")
    read_task_batch(bad, "HalfCheetahVel", verify_hash=True)  # valid again
    # the same seed gives the same data: the recollected file equals the original
    assert read_metadata(bad)["content_sha256"] == read_metadata(src / "task_01.parquet")["content_sha256"]


def test_a_test_split_collection_has_its_own_folder_tasks_and_seeds(tiny_data, tiny_cfg, tiny_root,
                                                                      tmp_path):
    """`mtbrl collect --split test`: the evaluation's test tasks, in a folder of its own, seeded
    apart from the training tasks; a rerun reuses the files; a training task's file in its
    place is not taken for a test task's."""
    import shutil

    from mtbrl.envs import task_set
    from mtbrl.pipeline.collect import (collection_dir, file_problem, run_collection, task_file,
                                        task_seed)

    train_dir, _ = tiny_data
    out = collection_dir(tiny_root, tiny_cfg, "test")
    assert out != train_dir and out.name.startswith("HalfCheetahVel-test-")
    assert collection_dir(tiny_root, tiny_cfg) == train_dir  # the training folder's name stands
    summaries = run_collection(tiny_cfg, out, show=False, split="test")
    tests = task_set("HalfCheetahVel", "test")[: tiny_cfg.evaluation.max_tasks]
    assert len(summaries) == len(tests) == 2 and not any(s.get("skipped") for s in summaries)
    for i, task in enumerate(tests):
        arrays, meta = read_task_batch(task_file(out, i), "HalfCheetahVel", verify_hash=True)
        assert meta["split"] == "test" and meta["task"] == task and meta["task_index"] == i
        assert meta["seed"] == task_seed(tiny_cfg.data_seed, i, "test") != task_seed(tiny_cfg.data_seed, i)
        train_obs = read_task_batch(task_file(train_dir, i), "HalfCheetahVel")[0]["obs"]
        assert not np.array_equal(arrays["obs"], train_obs)
    again = run_collection(tiny_cfg, out, show=False, split="test")
    assert all(s.get("skipped") for s in again)
    swapped = tmp_path / "swapped"
    shutil.copytree(out, swapped)
    shutil.copy(task_file(train_dir, 0), task_file(swapped, 0))
    assert file_problem(tiny_cfg, swapped, 0, tests[0], [0], "test") is not None
    assert file_problem(tiny_cfg, swapped, 1, tests[1], [1], "test") is None


@pytest.mark.learning
@pytest.mark.timeout(900)  # 60K SAC updates of 3 members: the suite's longest test
def test_sac_learns_to_track_the_target_velocity():
    """Three SACs (seeds) batched in one model as stage 0 batches tasks, on HalfCheetahVel's first
    training task (g = 0.69 m/s): after 20K steps the mean |v - g| of their last 5 episodes is
    below half of that of their first 3 (random actions).

    Averaged over three independent runs (15 and 9 episodes), the statistic has a third of one
    run's variance: the one-run, 14K-step version of this test passed on one install and failed
    on the next (0.44 against a bound of 0.43). Measured here over seeds 0-2 (9 runs): 0.42,
    0.64 and 0.59 of the bound.
    """
    from mtbrl.algos.online import ReplayBuffer, run_sac
    from mtbrl.algos.sac import SAC
    from mtbrl.envs import make_env, task_set
    from mtbrl.pipeline.runtime import seed_everything

    torch.set_num_threads(1)
    seed_everything(SEED)
    members, steps = 3, 20_000
    g = task_set("HalfCheetahVel", "train")[0]
    envs = [make_env("HalfCheetahVel", task=g, horizon=200) for _ in range(members)]
    cfg = SACConfig(policy_hidden=(64, 64), q_hidden=(64, 64), batch_size=128, lr=1e-3)
    agent = SAC(20, 6, 1.0, cfg, members=members)
    buffers = [ReplayBuffer(steps, 20, 6) for _ in range(members)]
    logs = run_sac(envs, agent, buffers, steps, random_steps=1000, updates_per_step=1,
                   batch_size=128, seeds=[3 * SEED + m for m in range(members)],
                   generator=torch.Generator().manual_seed(SEED))
    errors = np.array([[-i["reward_forward"] for i in log.info_means] for log in logs])
    first, last = errors[:, :3].mean(), errors[:, -5:].mean()
    print(f"g {g:.3f}: mean |v-g| first 3 episodes {errors[:, :3].mean(1).round(3)}, "
          f"last 5 {errors[:, -5:].mean(1).round(3)}")
    check("SAC: mean |v-g| of the last 5 episodes / (first 3 / 2), 3 members", last, 0.5 * first)
