"""Reading and writing task batch files: atomic writes, validated reads, one clear error each."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from mtbrl import __version__
from mtbrl.data.schema import (COLUMN_ORDER, FORMAT_VERSION, METADATA_KEY, VECTOR_COLUMNS,
                               transition_schema)
from mtbrl.errors import DataError
from mtbrl.fileio import atomic_path, read_parquet, write_atomic_text  # noqa: F401  (re-exported)

FLOAT_COLUMNS = ("obs", "action", "reward", "next_obs")
ARRAY_DTYPES = {"task_index": np.int32, "episode": np.int32, "step": np.int32,
                "obs": np.float32, "action": np.float32, "reward": np.float32,
                "next_obs": np.float32, "terminal": np.bool_, "truncated": np.bool_}


def content_hash(arrays: dict[str, np.ndarray]) -> str:
    """sha256 over the columns in schema order: the batch fingerprint used by the artifact cache."""
    digest = hashlib.sha256()
    for name in COLUMN_ORDER:
        digest.update(np.ascontiguousarray(arrays[name]).tobytes())
    return digest.hexdigest()


def write_task_batch(path: str | Path, arrays: dict[str, np.ndarray], metadata: dict[str, Any]) -> dict:
    """Write one task's transitions atomically; returns the metadata as stored.

    `arrays` holds every column of the schema; `metadata` at least `distribution` (more keys:
    task, split, seed, collector, episode_returns). Row count, widths, a content hash and the
    package version are added here.
    """
    arrays = {name: np.asarray(arrays[name], dtype=ARRAY_DTYPES[name]) for name in COLUMN_ORDER}
    n, obs_dim = arrays["obs"].shape
    act_dim = arrays["action"].shape[1]
    for name in COLUMN_ORDER:
        if len(arrays[name]) != n:
            raise DataError(f"{path}: column '{name}' has {len(arrays[name])} rows, expected {n}")
    check_values(path, arrays)
    meta = {**metadata, "format_version": FORMAT_VERSION, "package_version": __version__,
            "n_transitions": int(n), "obs_dim": int(obs_dim), "act_dim": int(act_dim),
            "content_sha256": content_hash(arrays)}
    schema = transition_schema(obs_dim, act_dim).with_metadata(
        {METADATA_KEY: json.dumps(meta).encode()})
    columns = []
    for field in schema:
        values = arrays[field.name]
        if field.name in VECTOR_COLUMNS:
            flat = pa.array(values.reshape(-1), type=pa.float32())
            columns.append(pa.FixedSizeListArray.from_arrays(flat, values.shape[1]))
        else:
            columns.append(pa.array(values, type=field.type))
    table = pa.Table.from_arrays(columns, schema=schema)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return meta


def read_metadata(path: str | Path) -> dict:
    """The file-level metadata alone (cheap: reads only the footer)."""
    path = Path(path)
    schema = read_parquet(path, "task batch", schema_only=True)
    raw = (schema.metadata or {}).get(METADATA_KEY)
    if raw is None:
        raise DataError(f"{path}: no '{METADATA_KEY.decode()}' metadata; not an mtbrl task batch")
    return json.loads(raw)


def check_values(path: str | Path, arrays: dict[str, np.ndarray]) -> None:
    """At least one transition, and no NaN or infinite observation, action or reward."""
    if len(arrays["reward"]) == 0:
        raise DataError(f"{path}: holds no transitions (0 rows); a task batch needs at least one")
    for name in FLOAT_COLUMNS:
        finite = np.isfinite(arrays[name])
        if not finite.all():
            bad = ~finite.reshape(len(finite), -1).all(axis=1)
            raise DataError(f"{path}: column '{name}' has NaN or infinite values in {int(bad.sum())} "
                            f"rows (first: row {int(np.argmax(bad))})")


def same_task(a: Any, b: Any) -> bool:
    """Tasks as stored in metadata (JSON) and as given (floats, lists, mappings) are equal."""
    def plain(value):
        return value.tolist() if hasattr(value, "tolist") else float(value)

    return json.loads(json.dumps(a, default=plain)) == json.loads(json.dumps(b, default=plain))


def read_task_batch(path: str | Path, distribution: str | None = None,
                    obs_dim: int | None = None, act_dim: int | None = None,
                    verify_hash: bool = False, task_index: int | None = None,
                    task: Any = None) -> tuple[dict, dict]:
    """Read and validate a task batch file; returns (arrays, metadata).

    Checks the columns, their widths (against `obs_dim`/`act_dim` when given, else the
    registered distribution's), the row count recorded at write time, the distribution, at
    least one row and finite values; with `task_index` (and `task`), that the file holds that
    task: a file copied into another task's slot is refused.
    """
    path = Path(path)
    meta = read_metadata(path)
    if distribution is not None and meta.get("distribution") != distribution:
        raise DataError(f"{path}: holds {meta.get('distribution')} data, expected {distribution}")
    if task_index is not None and meta.get("task_index") != task_index:
        raise DataError(f"{path}: holds task {meta.get('task_index')} ({meta.get('task')}), "
                        f"expected task {task_index}" + (f" ({task})" if task is not None else "")
                        + "; a file of another task's slot?")
    if task is not None and "task" in meta and not same_task(meta["task"], task):
        raise DataError(f"{path}: holds task {meta['task']}, expected task {task_index} = {task}")
    if distribution is not None and (obs_dim is None or act_dim is None):
        from mtbrl.envs import get_distribution

        spec = get_distribution(distribution)
        obs_dim, act_dim = obs_dim or spec.obs_dim, act_dim or spec.act_dim
    table = read_parquet(path, "task batch")
    for name in COLUMN_ORDER:
        if name not in table.column_names:
            raise DataError(f"{path}: missing column '{name}'; expected columns: "
                            f"{', '.join(COLUMN_ORDER)}")
    if table.num_rows != meta.get("n_transitions"):
        raise DataError(f"{path}: has {table.num_rows} rows but its metadata records "
                        f"{meta.get('n_transitions')} (truncated file)")
    widths = {"obs": obs_dim, "action": act_dim, "next_obs": obs_dim}
    arrays = {}
    for name in COLUMN_ORDER:
        column = table.column(name).combine_chunks()
        if name in VECTOR_COLUMNS:
            if not pa.types.is_fixed_size_list(column.type):
                raise DataError(f"{path}: column '{name}' must be a fixed-size list of float32")
            width = column.type.list_size
            if widths[name] is not None and width != widths[name]:
                raise DataError(f"{path}: column '{name}' has width {width}, expected "
                                f"{widths[name]}" + (f" for {distribution}" if distribution else ""))
            values = column.flatten().to_numpy(zero_copy_only=False).reshape(-1, width)
        else:
            values = column.to_numpy(zero_copy_only=False)
        arrays[name] = values.astype(ARRAY_DTYPES[name], copy=False)
    if verify_hash and content_hash(arrays) != meta.get("content_sha256"):
        raise DataError(f"{path}: content does not match the hash recorded at write time (corrupt)")
    check_values(path, arrays)
    if task_index is not None and (arrays["task_index"] != task_index).any():
        raise DataError(f"{path}: its task_index column holds other tasks than {task_index}")
    return arrays, meta


def task_batch_problem(path: str | Path, distribution: str, task_index: int | None = None,
                       task: Any = None) -> str | None:
    """Why the file cannot be used as that task's batch (one line), or None when it can."""
    if not Path(path).exists():
        return f"{path}: does not exist"
    try:
        read_task_batch(path, distribution, verify_hash=True, task_index=task_index, task=task)
    except DataError as exc:
        return str(exc)
    return None


def is_valid_task_batch(path: str | Path, distribution: str, task_index: int | None = None,
                        task: Any = None) -> bool:
    """True when the file exists, reads, and matches its metadata (used to skip finished work)."""
    return task_batch_problem(path, distribution, task_index, task) is None
