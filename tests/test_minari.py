"""Minari interop: export a task batch, import it back unchanged; foreign datasets; clear errors."""

from __future__ import annotations

import subprocess
import sys
import warnings

import minari  # the dev extra installs it: a broken install fails here instead of skipping
import numpy as np
import pytest

from mtbrl.data import read_task_batch, write_task_batch
from mtbrl.data.minari_io import export_minari, import_minari
from mtbrl.errors import DataError

COLUMNS = ("obs", "action", "reward", "next_obs", "terminal", "truncated", "episode", "step")


def make_batch(lengths=(10, 10, 10, 4), obs_dim=20, act_dim=6, seed=0):
    """Episodes that chain (next_obs[t] == obs[t + 1]); the last one is cut short (no flag)."""
    rng = np.random.default_rng(seed)
    cols = {k: [] for k in COLUMNS}
    for e, n in enumerate(lengths):
        seq = rng.normal(size=(n + 1, obs_dim)).astype(np.float32)
        cols["obs"].append(seq[:-1])
        cols["next_obs"].append(seq[1:])
        cols["action"].append(rng.uniform(-1, 1, (n, act_dim)).astype(np.float32))
        cols["reward"].append(rng.normal(size=n).astype(np.float32))
        cols["episode"].append(np.full(n, e, np.int32))
        cols["step"].append(np.arange(n, dtype=np.int32))
        terminal, truncated = np.zeros(n, bool), np.zeros(n, bool)
        if e == 1:
            terminal[-1] = True
        elif e < len(lengths) - 1:
            truncated[-1] = True
        cols["terminal"].append(terminal)
        cols["truncated"].append(truncated)
    arrays = {k: np.concatenate(v) for k, v in cols.items()}
    arrays["task_index"] = np.full(len(arrays["reward"]), 2, np.int32)
    return arrays


META = {"distribution": "HalfCheetahVel", "task_index": 2, "task": 1.25, "split": "test",
        "seed": 7, "collector": {"algorithm": "sac", "horizon": 10},
        "episode_returns": [1.0, 2.0, 3.0]}


def test_round_trip_is_identical(tmp_path):
    arrays = make_batch()
    src = tmp_path / "task_02.parquet"
    written = write_task_batch(src, arrays, META)
    root = tmp_path / "minari"
    folder = export_minari(src, "mtbrl/cheetah-vel-v0", data_path=root)
    assert folder == str(root / "mtbrl" / "cheetah-vel-v0")
    assert not [p for p in (root / "mtbrl").iterdir() if p.name.startswith(".")], "no temp dir left"

    dataset = minari.MinariDataset(root / "mtbrl" / "cheetah-vel-v0" / "data")
    assert dataset.total_episodes == 4 and dataset.total_steps == 34
    last = dataset[3]
    assert last.truncations[-1] and not last.terminations[-1], "cut episode exported as truncated"
    np.testing.assert_array_equal(last.observations[-1], arrays["next_obs"][-1])

    out = tmp_path / "imported.parquet"
    meta = import_minari("mtbrl/cheetah-vel-v0", out, "HalfCheetahVel", task_index=2, data_path=root)
    back, stored = read_task_batch(out, "HalfCheetahVel", verify_hash=True)
    for name in COLUMNS:
        np.testing.assert_array_equal(back[name], arrays[name], err_msg=name)
    assert stored == meta
    assert meta["content_sha256"] == written["content_sha256"]
    assert meta["source"] == "minari:mtbrl/cheetah-vel-v0"
    for key in ("distribution", "task", "split", "seed", "collector", "episode_returns"):
        assert meta[key] == META[key], key

    with pytest.raises(DataError, match="already exists"):
        export_minari(src, "mtbrl/cheetah-vel-v0", data_path=root)


def test_wrong_observation_width_is_one_clear_error(tmp_path):
    src = tmp_path / "narrow.parquet"
    write_task_batch(src, make_batch(lengths=(5,), obs_dim=17), {"distribution": "HalfCheetahVel"})
    export_minari(src, "narrow-v0", data_path=tmp_path)
    with pytest.raises(DataError, match="observation width 17, expected width 20 for HalfCheetahVel"):
        import_minari("narrow-v0", tmp_path / "out.parquet", "HalfCheetahVel", data_path=tmp_path)
    assert not (tmp_path / "out.parquet").exists()


def test_foreign_dataset_takes_task_from_argument(tmp_path, monkeypatch):
    import gymnasium
    from minari.data_collector.episode_buffer import EpisodeBuffer

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    rng = np.random.default_rng(1)
    # float64 observations (as in D4RL-derived datasets); float32 actions
    buffers = [EpisodeBuffer(observations=rng.normal(size=(6, 20)),
                             actions=rng.uniform(-1, 1, (5, 6)).astype(np.float32),
                             rewards=np.ones(5), terminations=[False] * 4 + [True],
                             truncations=[False] * 5) for _ in range(2)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        minari.create_dataset_from_buffers(
            "other-v1", buffers, observation_space=gymnasium.spaces.Box(-np.inf, np.inf, (20,), np.float64),
            action_space=gymnasium.spaces.Box(-1, 1, (6,)), data_format="arrow")
    meta = import_minari("other-v1", tmp_path / "t.parquet", "HalfCheetahVel", task=0.5, task_index=4)
    back, _ = read_task_batch(tmp_path / "t.parquet", "HalfCheetahVel")
    assert meta["task"] == 0.5 and meta["source"] == "minari:other-v1" and meta["split"] == "train"
    assert meta["episode_returns"] == [5.0, 5.0] and meta["n_transitions"] == 10
    np.testing.assert_array_equal(back["episode"], np.repeat([0, 1], 5))
    np.testing.assert_array_equal(back["step"], np.tile(np.arange(5), 2))
    assert (back["task_index"] == 4).all() and back["terminal"].sum() == 2


def test_missing_dataset_and_missing_package(tmp_path, monkeypatch):
    with pytest.raises(DataError, match="'absent-v0' not found"):
        import_minari("absent-v0", tmp_path / "x.parquet", "HalfCheetahVel", data_path=tmp_path)
    monkeypatch.setitem(sys.modules, "minari", None)
    with pytest.raises(DataError, match=r"pip install 'mtbrl\[minari\]'"):
        export_minari(tmp_path / "x.parquet", "x-v0", data_path=tmp_path)


def test_mtbrl_data_does_not_import_minari():
    code = "import sys, mtbrl.data, mtbrl.data.minari_io; assert 'minari' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
