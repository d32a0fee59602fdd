"""The one results schema (docs/results.md) and its storage: a folder of Parquet parts.

A results table is a Parquet *dataset*: `<table>/<trial_id>/<lo>-<hi>.parquet`, one part per
trial and range of units (stage-2 epochs, or a transfer trial's curves), read back whole by
`pandas.read_parquet(table)` or `pyarrow.parquet.read_table(table)`. A trial buffers its rows and
writes a part every few units, so writing costs what a report adds, never the table so far;
when the trial finishes its parts are compacted into one. The table may be a local path or a
URI that pyarrow's file systems open (s3://, gs://, file://), so trials on other machines write
to it directly.

Every part goes to a temporary name (ignored by readers: it starts with a dot) and is moved into
place. The rows a trial has not written yet travel in its checkpoint (`ResultsWriter.state_dict`);
a trial restarted from a checkpoint first removes what it wrote after that checkpoint, so a run
killed at any point and resumed has every row once. Two repairs make compaction crash-safe: a
part whose range lies inside another part's is a leftover and is removed.
"""

from __future__ import annotations

import json
import re
import time
import typing
import uuid
from dataclasses import is_dataclass
from typing import Any, Iterable, Sequence

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as ds
import pyarrow.fs as pafs
import pyarrow.parquet as pq

from mtbrl.errors import DataError

F64, I64, STR = pa.float64(), pa.int64(), pa.string()
IDENTITY = [
    ("experiment", STR), ("trial_id", STR), ("kind", STR), ("method", STR), ("ablation", STR),
    ("distribution", STR), ("preset", STR), ("seed", I64), ("data_seed", I64),
    ("params", STR),  # every override that distinguishes the trial (JSON)
]
BODY = [
    # progress
    ("epoch", I64), ("gradient_steps", I64), ("env_steps", I64), ("wall_s", F64),
    # training metrics (null where a method has no such loss)
    ("loss", F64), ("q_loss", F64), ("g_loss", F64), ("xi_loss", F64), ("kl", F64),
    ("triplet_loss", F64), ("accepted_frac", F64), ("critic_loss", F64), ("actor_loss", F64),
    ("vae_loss", F64), ("policy_loss", F64),
    # per training task i: the fraction of the other tasks' context transitions that i's ensembles
    # accepted (the official num_selected_trans_other_tasks, as a fraction), epoch mean
    ("accepted_frac_per_task", pa.list_(F64)),
    # evaluation on one task (task_index -1: an epoch without evaluation)
    ("split", STR), ("task_index", I64), ("task", STR), ("return", F64),
    ("first_episode_return", F64), ("episode_returns", pa.list_(F64)), ("mean_return", F64),
    # provenance
    ("package_version", STR), ("git_commit", STR), ("config_hash", STR),
    ("stage0_s", F64), ("stage1_s", F64), ("artifact_hashes", STR),
]
# The settings every row carries as a column named by its dotted key, whatever the sweep varies:
# the ones the paper's figures tell runs apart by. A sweep adds a column for each key it sweeps.
SETTINGS = ("distill.margin", "distill.reward_threshold", "distill.next_state_threshold",
            "distill.triplet_anchor", "distill.kl_reduction", "teachers.reward_ensemble.members",
            "transfer.sac.policy_target_rate")
NOT_SETTINGS = {"experiment", "kind", "method", "distribution", "preset", "seed", "data_seed"}
METRIC_COLUMNS = ("loss", "q_loss", "g_loss", "xi_loss", "kl", "triplet_loss", "accepted_frac",
                  "critic_loss", "actor_loss", "vae_loss", "policy_loss")
ROW_KEY = ("trial_id", "kind", "method", "epoch", "env_steps", "task_index")
SMOOTH_WINDOW = 30  # the official plots: the mean of the previous 30 evaluations
FLUSH_UNITS, FLUSH_S = 10, 10.0  # a trial writes a part every 10 units or 10 s, and at its end
LEGACY = {"margin": "distill.margin", "reward_threshold": "distill.reward_threshold",
          "next_state_threshold": "distill.next_state_threshold",
          "reward_members": "teachers.reward_ensemble.members",
          "triplet_anchor": "distill.triplet_anchor", "kl_reduction": "distill.kl_reduction",
          "policy_target_rate": "transfer.sac.policy_target_rate"}  # mtbrl <= 0.x column names
_PART = re.compile(r"^(\d+)-(\d+)\.parquet$")


# ---------------------------------------------------------------- schema and values

def setting_keys(params: Iterable[str] = ()) -> list[str]:
    """The dotted-key columns of a table whose sweep varies `params`: SETTINGS, then the rest."""
    extra = sorted(set(params) - set(SETTINGS) - NOT_SETTINGS)
    return [*SETTINGS, *extra]


def _arrow_type(tp: Any) -> pa.DataType:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Union or type(tp).__name__ == "UnionType":
        inner = [a for a in args if a is not type(None)]
        return _arrow_type(inner[0]) if len(inner) == 1 else STR
    if origin is typing.Literal:
        return STR
    return {bool: pa.bool_(), int: I64, float: F64, str: STR}.get(tp, STR)  # tuples: JSON


def setting_type(key: str) -> pa.DataType:
    """The Arrow type of the config setting `key` (dotted), from the config's type hints."""
    from mtbrl.config import ExperimentConfig

    cls: Any = ExperimentConfig
    *path, last = key.split(".")
    for part in path:
        cls = typing.get_type_hints(cls)[part]
    tp = typing.get_type_hints(cls)[last]
    return STR if is_dataclass(tp) else _arrow_type(tp)


def results_schema(params: Iterable[str] = ()) -> pa.Schema:
    """SCHEMA with one column per setting key (SETTINGS and the sweep's `params`), after the
    identity columns."""
    keys = [(k, setting_type(k)) for k in setting_keys(params)]
    return pa.schema(IDENTITY + keys + BODY)


def setting_value(cfg, key: str) -> Any:
    """The value of the dotted key `key` in `cfg`, as the config holds it."""
    value = cfg
    for part in key.split("."):
        value = getattr(value, part)
    return value


def setting_values(cfg, keys: Sequence[str]) -> dict[str, Any]:
    """The value of each dotted key in `cfg` as its column holds it (lists/tuples as JSON)."""
    out = {}
    for key in keys:
        value = setting_value(cfg, key)
        if is_dataclass(value) or isinstance(value, (list, tuple, dict)):
            from mtbrl.config import to_dict

            value = json.dumps(to_dict(value), sort_keys=True)
        out[key] = value
    return out


SCHEMA = results_schema()  # the columns every results table has
COLUMNS = SCHEMA.names
LATER_COLUMNS = ("accepted_frac_per_task",)


def to_table(rows: list[dict], schema: pa.Schema | None = None) -> pa.Table:
    schema = schema or SCHEMA
    return pa.Table.from_pylist([{c: r.get(c) for c in schema.names} for r in rows], schema=schema)


def smoothed_last(values: Sequence[float], window: int = SMOOTH_WINDOW) -> float | None:
    """The smoothed curve's last value as the paper plots it: the mean of the `window`
    evaluations before the last one (None with fewer than two evaluations)."""
    before = [v for v in values[:-1] if v is not None][-window:]
    return sum(before) / len(before) if before else None


# ---------------------------------------------------------------- storage

def location(table: str | Any) -> tuple[pafs.FileSystem, str]:
    """(file system, path) of a local path or a URI."""
    text = str(table)
    if "://" in text:
        return pafs.FileSystem.from_uri(text)
    import os

    return pafs.LocalFileSystem(), os.path.abspath(text)


def _join(*parts: str) -> str:
    return "/".join(p.rstrip("/") for p in parts)


def _kind(fs: pafs.FileSystem, path: str) -> pafs.FileType:
    return fs.get_file_info(path).type


def _parts(fs: pafs.FileSystem, trial_dir: str) -> list[tuple[int, int, str]]:
    infos = fs.get_file_info(pafs.FileSelector(trial_dir, allow_not_found=True))
    out = []
    for info in infos:
        match = _PART.match(info.base_name)
        if match and info.type == pafs.FileType.File:
            out.append((int(match[1]), int(match[2]), info.path))
    return sorted(out)


def _delete(fs: pafs.FileSystem, path: str) -> None:
    try:
        fs.delete_file(path)
    except FileNotFoundError:  # another repair got there first
        pass


def _write_part(fs: pafs.FileSystem, trial_dir: str, lo: int, hi: int, table: pa.Table) -> str:
    final = _join(trial_dir, f"{lo:06d}-{hi:06d}.parquet")
    tmp = _join(trial_dir, f".{lo:06d}-{hi:06d}.{uuid.uuid4().hex[:8]}.tmp")
    fs.create_dir(trial_dir, recursive=True)
    try:
        pq.write_table(table, tmp, filesystem=fs)
        fs.move(tmp, final)
    finally:
        if _kind(fs, tmp) != pafs.FileType.NotFound:
            _delete(fs, tmp)
    return final


def _read_parts(fs: pafs.FileSystem, paths: list[str]) -> pa.Table:
    tables = [pq.read_table(p, filesystem=fs) for p in paths]
    return pa.concat_tables(tables, promote_options="default")


def tidy(table: str, trial_id: str, done_through: int | None = None) -> None:
    """Repair one trial's parts: drop a part inside another (a crash during compaction left it),
    then, with `done_through`, drop the units after it (a crashed run wrote them after the
    checkpoint being resumed; they will be written again)."""
    fs, root = location(table)
    trial_dir = _join(root, trial_id)
    parts = _parts(fs, trial_dir)
    for lo, hi, path in parts:
        if any((a, b) != (lo, hi) and a <= lo and hi <= b for a, b, _ in parts):
            _delete(fs, path)
    if done_through is None:
        return
    for lo, hi, path in _parts(fs, trial_dir):
        if lo > done_through:
            _delete(fs, path)
        elif hi > done_through:  # a part across the checkpoint: keep its units up to it
            kept = pq.read_table(path, filesystem=fs).filter(pc.field("epoch") <= done_through)
            _write_part(fs, trial_dir, lo, done_through, kept)
            _delete(fs, path)


def compact(table: str, trial_id: str) -> pa.Table | None:
    """Merge a trial's parts into one (a crash between writing it and deleting the others
    leaves parts inside it, which `tidy` drops); returns the trial's rows."""
    tidy(table, trial_id)
    fs, root = location(table)
    trial_dir = _join(root, trial_id)
    parts = _parts(fs, trial_dir)
    if not parts:
        return None
    rows = _read_parts(fs, [p for *_, p in parts])
    if len(parts) > 1:
        _write_part(fs, trial_dir, parts[0][0], max(hi for _, hi, _ in parts), rows)
        for *_, path in parts:
            _delete(fs, path)
    return rows


def prepare(table: str) -> None:
    """Before writers start: turn a single-file table of an older mtbrl into parts, and repair
    every trial's parts."""
    fs, root = location(table)
    legacy = root + ".legacy"
    if _kind(fs, root) == pafs.FileType.File:
        fs.move(root, legacy)
    if _kind(fs, legacy) == pafs.FileType.File:
        old = _with_legacy_names(pq.read_table(legacy, filesystem=fs))
        for trial_id in sorted(set(old.column("trial_id").to_pylist())):
            rows = old.filter(pc.field("trial_id") == trial_id)
            epochs = [e for e in rows.column("epoch").to_pylist() if e is not None] or [0]
            _write_part(fs, _join(root, trial_id), min(epochs), max(epochs), rows)
        fs.delete_file(legacy)
    if _kind(fs, root) == pafs.FileType.Directory:
        for info in fs.get_file_info(pafs.FileSelector(root)):
            if info.type == pafs.FileType.Directory and not info.base_name.startswith((".", "_")):
                tidy(table, info.base_name)


def _with_legacy_names(table: pa.Table) -> pa.Table:
    names = [LEGACY.get(n, n) if n in LEGACY and LEGACY[n] not in table.column_names else n
             for n in table.column_names]
    return table.rename_columns(names)


class ResultsWriter:
    """One trial's rows, appended to the results table `table` as parts of `units`.

    `add(unit, rows)` buffers; a part is written every FLUSH_UNITS units or FLUSH_S seconds
    and by `flush()`. `state_dict()` (saved in the trial's checkpoint) holds the buffered rows
    and the last unit written; `start(state)` restores it and removes later units."""

    def __init__(self, table: str, trial_id: str, schema: pa.Schema | None = None,
                 flush_units: int = FLUSH_UNITS, flush_s: float = FLUSH_S):
        self.table, self.trial_id = str(table), trial_id
        self.schema = schema or SCHEMA
        self.flush_units, self.flush_s = flush_units, flush_s
        self.fs, root = location(self.table)
        self.dir = _join(root, trial_id)
        self.written, self.pending, self.since = -1, [], time.time()

    def start(self, state: dict | None = None) -> "ResultsWriter":
        state = state or {}
        self.written = int(state.get("written", -1))
        self.pending = [(int(u), list(r)) for u, r in state.get("pending", [])]
        fs, root = location(self.table)
        if _kind(fs, root) == pafs.FileType.File:
            raise DataError(f"{self.table}: a single-file results table of an older mtbrl; "
                            "convert it first (mtbrl.data.results.prepare)")
        tidy(self.table, self.trial_id, self.written)
        self.since = time.time()
        return self

    def add(self, unit: int, rows: list[dict], final: bool = False) -> None:
        self.pending.append((int(unit), rows))
        if final or len(self.pending) >= self.flush_units or time.time() - self.since >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        if self.pending:
            units = [u for u, _ in self.pending]
            rows = [r for _, batch in self.pending for r in batch]
            _write_part(self.fs, self.dir, min(units), max(units), to_table(rows, self.schema))
            self.written = max(self.written, *units)
            self.pending = []
        self.since = time.time()

    def state_dict(self) -> dict:
        return {"written": self.written, "pending": [(u, list(r)) for u, r in self.pending]}


# ---------------------------------------------------------------- reading

def read_results(path: str, what: str = "results") -> pa.Table:
    """Read and validate a results table (a folder of parts, or one Parquet file); one clear
    error for a missing, truncated or foreign one. Parts with different setting columns are
    read with the union of their columns."""
    fs, root = location(path)
    kind = _kind(fs, root)
    if kind == pafs.FileType.NotFound:
        raise DataError(f"{path}: {what} table does not exist")
    for attempt in range(3):  # a part may be compacted away between listing and reading it
        try:
            if kind == pafs.FileType.File:
                table = _with_legacy_names(pq.read_table(root, filesystem=fs))
            else:
                dataset = ds.dataset(root, filesystem=fs, format="parquet")
                frags = list(dataset.get_fragments())
                if not frags:
                    return SCHEMA.empty_table()
                schema = pa.unify_schemas([f.physical_schema for f in frags])
                table = ds.dataset([f.path for f in frags], schema=schema, filesystem=fs,
                                   format="parquet").to_table()
            break
        except FileNotFoundError:
            if attempt == 2:
                raise
        except (pa.ArrowInvalid, OSError) as exc:
            raise DataError(f"{path}: not a readable Parquet table (truncated or corrupt: "
                            f"{exc})") from None
    for name in LATER_COLUMNS:  # added after the first tables were written: null in older ones
        if name not in table.column_names and table.num_columns:
            field = SCHEMA.field(name)
            table = table.append_column(field, pa.nulls(table.num_rows, field.type))
    missing = [c for c in COLUMNS if c not in table.column_names]
    if missing:
        raise DataError(f"{path}: missing column '{missing[0]}'; not an mtbrl {what} table")
    body = {c for c, _ in BODY}
    order = [*[c for c in table.column_names if c not in body], *[c for c, _ in BODY]]
    return table.select(order)


def new_parts(path: str, trial_id: str, seen: set[str]) -> list[dict]:
    """The rows of `trial_id`'s parts not in `seen` (their paths, updated): for progress lines."""
    fs, root = location(path)
    fresh = [p for *_, p in _parts(fs, _join(root, trial_id)) if p not in seen]
    rows = []
    for p in fresh:
        try:
            rows += pq.read_table(p, filesystem=fs).to_pylist()
            seen.add(p)
        except (FileNotFoundError, OSError, pa.ArrowInvalid):
            continue  # compacted or being replaced: the next look finds it
    return rows
