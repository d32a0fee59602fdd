"""Stage 0 through Ray: files, returns, resumable re-runs; and SAC actually learning."""

from __future__ import annotations

import numpy as np
import torch

from mtbrl.config import SACConfig
from mtbrl.data import read_metadata, read_task_batch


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


def test_sac_learns_to_track_the_target_velocity():
    """On one HalfCheetahVel task, mean |v - g| of the last episodes <= half of the first ones."""
    from mtbrl.algos.online import ReplayBuffer, run_sac
    from mtbrl.algos.sac import SAC
    from mtbrl.envs import make_env, task_set
    from mtbrl.pipeline.runtime import seed_everything

    torch.set_num_threads(1)
    seed_everything(0)
    env = make_env("HalfCheetahVel", task=task_set("HalfCheetahVel", "train")[0], horizon=200)
    cfg = SACConfig(policy_hidden=(64, 64), q_hidden=(64, 64), batch_size=128, lr=1e-3)
    agent = SAC(20, 6, 1.0, cfg)
    steps = 14_000
    buffer = ReplayBuffer(steps, 20, 6)
    log, = run_sac([env], agent, [buffer], steps, random_steps=1000, updates_per_step=1,
                   batch_size=128, seeds=[0], generator=torch.Generator().manual_seed(0))
    errors = [-m["reward_forward"] for m in log.info_means]
    first, last = np.mean(errors[:3]), np.mean(errors[-5:])  # 200-step episodes
    assert last <= 0.5 * first, f"mean |v-g| first episodes {first:.3f}, last {last:.3f}"


def test_humanoid_batches_hold_normalised_actions_and_say_so(tmp_path):
    """Stage 0 stores the actions the learners took, in [-1, 1] (the humanoid's controls are +-0.4),
    and the file's metadata records it, with the env options the data was collected under."""
    from mtbrl.config import CollectConfig, EnvConfig
    from mtbrl.envs import task_set
    from mtbrl.pipeline.collect import collect_tasks

    torch.set_num_threads(1)
    cfg = CollectConfig(interactions=40, sac_steps=40, random_steps=40, horizon=20,
                        sac=SACConfig(policy_hidden=(8,), q_hidden=(8,), batch_size=8))
    path = tmp_path / "task_00.parquet"
    collect_tasks("HumanoidDir-M", [0], [task_set("HumanoidDir-M", "train")[0]], cfg, [0], [path],
                  env_cfg=EnvConfig(contact_forces="live"))
    arrays, meta = read_task_batch(path, "HumanoidDir-M", verify_hash=True)
    assert np.abs(arrays["action"]).max() <= 1.0 and np.abs(arrays["action"]).max() > 0.9
    assert meta["actions"] == {"normalised": True, "low": -1.0, "high": 1.0, "ctrl_range": [-0.4, 0.4]}
    assert meta["env"] == {"contact_forces": "live"}
