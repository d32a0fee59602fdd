"""Task batch files: round trips, validation errors, sampling."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

from mtbrl.data import MultiTaskBatch, TaskBatch, read_task_batch, write_task_batch
from mtbrl.data.io import is_valid_task_batch, read_metadata
from mtbrl.errors import DataError


def make_arrays(n=50, obs_dim=20, act_dim=6, seed=0):
    rng = np.random.default_rng(seed)
    return {
        "task_index": np.full(n, 3, np.int32), "episode": np.arange(n, dtype=np.int32) // 10,
        "step": np.arange(n, dtype=np.int32) % 10,
        "obs": rng.normal(size=(n, obs_dim)).astype(np.float32),
        "action": rng.uniform(-1, 1, (n, act_dim)).astype(np.float32),
        "reward": rng.normal(size=n).astype(np.float32),
        "next_obs": rng.normal(size=(n, obs_dim)).astype(np.float32),
        "terminal": rng.random(n) < 0.1, "truncated": np.arange(n) % 10 == 9,
    }


def test_round_trip_gives_identical_arrays(tmp_path):
    arrays = make_arrays()
    path = tmp_path / "task_03.parquet"
    write_task_batch(path, arrays, {"distribution": "HalfCheetahVel", "task": 0.7, "split": "train",
                                    "seed": 3, "episode_returns": [-1.0, -2.0]})
    back, meta = read_task_batch(path, "HalfCheetahVel", verify_hash=True)
    for name, values in arrays.items():
        np.testing.assert_array_equal(back[name], values)
        assert back[name].dtype == values.dtype
    assert meta["task"] == 0.7 and meta["episode_returns"] == [-1.0, -2.0]
    assert meta["n_transitions"] == 50 and meta["package_version"]
    assert pq.read_schema(path).field("obs").type == pa.list_(pa.float32(), 20)
    assert not list(tmp_path.glob("*.tmp")), "no temporary file is left behind"


def test_truncated_file_is_one_clear_error(tmp_path):
    path = tmp_path / "t.parquet"
    write_task_batch(path, make_arrays(), {"distribution": "HalfCheetahVel"})
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match=r"t\.parquet: not a readable Parquet file \(truncated"):
        read_task_batch(path, "HalfCheetahVel")
    assert not is_valid_task_batch(path, "HalfCheetahVel")


def test_wrong_width_and_distribution_mismatch(tmp_path):
    path = tmp_path / "w.parquet"
    write_task_batch(path, make_arrays(obs_dim=17), {"distribution": "HalfCheetahVel"})
    with pytest.raises(DataError, match="column 'obs' has width 17, expected 20 for HalfCheetahVel"):
        read_task_batch(path, "HalfCheetahVel")
    with pytest.raises(DataError, match="holds HalfCheetahVel data, expected AntDir"):
        read_task_batch(path, "AntDir")


def test_missing_column_missing_file_and_foreign_parquet(tmp_path):
    path = tmp_path / "m.parquet"
    write_task_batch(path, make_arrays(), {"distribution": "HalfCheetahVel"})
    table = pq.read_table(path)
    pq.write_table(table.drop(["reward"]), path)  # keeps the schema metadata
    with pytest.raises(DataError, match="missing column 'reward'"):
        read_task_batch(path, "HalfCheetahVel")
    with pytest.raises(DataError, match="does not exist"):
        read_task_batch(tmp_path / "nope.parquet")
    foreign = tmp_path / "f.parquet"
    pq.write_table(pa.table({"x": [1, 2]}), foreign)
    with pytest.raises(DataError, match="not an mtbrl task batch"):
        read_metadata(foreign)


def test_rows_cut_after_writing_are_detected(tmp_path):
    path = tmp_path / "r.parquet"
    write_task_batch(path, make_arrays(), {"distribution": "HalfCheetahVel"})
    table = pq.read_table(path)
    pq.write_table(table.slice(0, 20), path)
    with pytest.raises(DataError, match="has 20 rows but its metadata records 50"):
        read_task_batch(path, "HalfCheetahVel")


def test_task_batch_sampling_shapes_and_context(tmp_path):
    arrays = make_arrays(n=100)
    batch = TaskBatch.from_arrays(arrays)
    gen = torch.Generator().manual_seed(0)
    tr = batch.sample(32, gen)
    assert tr.obs.shape == (32, 20) and tr.reward.shape == (32, 1) and tr.terminal.shape == (32, 1)
    ctx = batch.sample_context(16, gen)
    assert ctx.shape == (16, batch.transition_dim) == (16, 47)
    # sampled rows are rows of the batch
    rows = {tuple(r) for r in np.round(arrays["obs"], 5)}
    assert all(tuple(r) in rows for r in np.round(tr.obs.numpy(), 5))


def test_multitask_batch_samples_each_task_from_its_own_rows():
    a = TaskBatch.from_arrays({**make_arrays(n=40), "reward": np.zeros(40, np.float32)})
    b = TaskBatch.from_arrays({**make_arrays(n=60, seed=1), "reward": np.ones(60, np.float32)})
    multi = MultiTaskBatch([a, b])
    tr = multi.sample(500, torch.Generator().manual_seed(0))
    assert tr.obs.shape == (2, 500, 20)
    assert torch.all(tr.reward[0] == 0) and torch.all(tr.reward[1] == 1)
    only_b = multi.sample(10, tasks=torch.tensor([1]))
    assert only_b.obs.shape == (1, 10, 20) and torch.all(only_b.reward == 1)
