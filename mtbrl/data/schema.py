"""The transition schema of a task batch file: one Parquet file per task, fixed-size list columns."""

from __future__ import annotations

import pyarrow as pa

FORMAT_VERSION = 1
METADATA_KEY = b"mtbrl.task_batch"
SCALAR_COLUMNS = {
    "task_index": pa.int32(),
    "episode": pa.int32(),
    "step": pa.int32(),
    "reward": pa.float32(),
    "terminal": pa.bool_(),
    "truncated": pa.bool_(),
}
VECTOR_COLUMNS = ("obs", "action", "next_obs")
COLUMN_ORDER = ("task_index", "episode", "step", "obs", "action", "reward", "next_obs",
                "terminal", "truncated")


def transition_schema(obs_dim: int, act_dim: int) -> pa.Schema:
    """(task_index, episode, step, obs, action, reward, next_obs, terminal, truncated)."""
    widths = {"obs": obs_dim, "action": act_dim, "next_obs": obs_dim}
    return pa.schema([
        pa.field(name, pa.list_(pa.float32(), widths[name]), nullable=False)
        if name in VECTOR_COLUMNS else pa.field(name, SCALAR_COLUMNS[name], nullable=False)
        for name in COLUMN_ORDER
    ])
