"""The one results schema (docs/results.md): rows of (trial, epoch or env step, task), in Parquet.

Writers upsert: a row whose key (trial, kind, method, epoch, env_steps, task) is written again
replaces the old one, so repeating an epoch after a resume never duplicates it; every write goes
to a temporary file renamed into place.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from mtbrl import __version__
from mtbrl.fileio import atomic_path, read_parquet
from mtbrl.errors import DataError

F64, I64, STR = pa.float64(), pa.int64(), pa.string()
SCHEMA = pa.schema([
    # identity
    ("experiment", STR), ("trial_id", STR), ("kind", STR), ("method", STR), ("ablation", STR),
    ("distribution", STR), ("preset", STR), ("seed", I64), ("data_seed", I64),
    # swept parameters (the full set of overrides is in `params`, JSON)
    ("margin", F64), ("reward_threshold", F64), ("next_state_threshold", F64),
    ("reward_members", I64), ("triplet_anchor", STR), ("kl_reduction", STR),
    ("policy_target_rate", F64), ("params", STR),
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
])
COLUMNS = SCHEMA.names
METRIC_COLUMNS = ("loss", "q_loss", "g_loss", "xi_loss", "kl", "triplet_loss", "accepted_frac",
                  "critic_loss", "actor_loss", "vae_loss", "policy_loss")
ROW_KEY = ("trial_id", "kind", "method", "epoch", "env_steps", "task_index")
# columns added after the first tables were written: null in a table that predates them
LATER_COLUMNS = ("accepted_frac_per_task",)


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=5, cwd=Path(__file__).parent)
        return out.stdout.strip() if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        return ""


def identity(cfg, experiment: str, trial_id: str, params: dict | None = None,
             stage_times: tuple[float, float] = (0.0, 0.0), artifacts: dict | None = None) -> dict:
    """The identity, swept-parameter and provenance columns of every row of one run."""
    ablation = cfg.method if cfg.method in ("no_relabelling", "no_triplet", "neither") else "none"
    if cfg.teachers.reward_ensemble.members == 1 and cfg.method in ("full", "no_triplet"):
        ablation = "single_reward_network" if ablation == "none" else f"{ablation}+single_reward_network"
    return {
        "experiment": experiment, "trial_id": trial_id, "method": cfg.method, "ablation": ablation,
        "distribution": cfg.distribution, "preset": cfg.preset, "seed": cfg.seed,
        "data_seed": cfg.data_seed, "margin": cfg.distill.margin,
        "reward_threshold": cfg.distill.reward_threshold,
        "next_state_threshold": cfg.distill.next_state_threshold,
        "reward_members": cfg.teachers.reward_ensemble.members,
        "triplet_anchor": cfg.distill.triplet_anchor, "kl_reduction": cfg.distill.kl_reduction,
        "policy_target_rate": cfg.transfer.sac.policy_target_rate,
        "params": json.dumps(params or {}, sort_keys=True, default=str),
        "package_version": __version__, "git_commit": git_commit(),
        "config_hash": cfg.section_hash("distribution", "method", "seed", "data_seed", "env", "collect",
                                        "teachers", "distill", "contextual_bcq", "pearl", "stage2",
                                        "evaluation", "transfer"),
        "stage0_s": stage_times[0], "stage1_s": stage_times[1],
        "artifact_hashes": json.dumps(artifacts or {}, sort_keys=True),
    }


def epoch_rows(ident: dict, kind: str, progress: dict, metrics: dict,
               evaluations: list[tuple[int, Any, Any]] | None, split: str = "test") -> list[dict]:
    """Rows of one epoch (or one evaluation point): one per evaluated task, or one without."""
    from mtbrl.algos.distill import ACCEPTED_PER_TASK  # here: reading results needs no torch

    base = {**ident, "kind": kind, **progress,
            **{k: float(metrics[k]) for k in METRIC_COLUMNS if metrics.get(k) is not None}}
    per_task = sorted((int(k[len(ACCEPTED_PER_TASK):]), float(v)) for k, v in metrics.items()
                      if k.startswith(ACCEPTED_PER_TASK))
    if per_task:
        base["accepted_frac_per_task"] = [v for _, v in per_task]
    if not evaluations:
        return [{**base, "task_index": -1}]
    mean = sum(e.reported_return for _, _, e in evaluations) / len(evaluations)
    return [{**base, "split": split, "task_index": i, "task": json.dumps(task),
             "return": e.reported_return, "first_episode_return": e.episode_returns[0],
             "episode_returns": [float(r) for r in e.episode_returns], "mean_return": mean}
            for i, task, e in evaluations]


def to_table(rows: list[dict]) -> pa.Table:
    return pa.Table.from_pylist([{c: r.get(c) for c in COLUMNS} for r in rows], schema=SCHEMA)


def read_results(path: str | Path) -> pa.Table:
    """Read and validate a results file (one clear error for a missing or truncated one)."""
    path = Path(path)
    table = read_parquet(path, "results")
    for name in LATER_COLUMNS:
        if name not in table.column_names:
            table = table.append_column(SCHEMA.field(name), pa.nulls(table.num_rows, SCHEMA.field(name).type))
    missing = [c for c in COLUMNS if c not in table.column_names]
    if missing:
        raise DataError(f"{path}: missing column '{missing[0]}'; not an mtbrl results table")
    return table.select(COLUMNS).cast(SCHEMA)


def write_table(path: str | Path, table: pa.Table) -> None:
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def upsert(path: str | Path, rows: list[dict]) -> pa.Table:
    """Add `rows` to the table at `path`, replacing rows with the same ROW_KEY; atomic."""
    new = to_table(rows)
    path = Path(path)
    if path.exists():
        old = read_results(path)
        keys = {tuple(r[k] for k in ROW_KEY) for r in new.select(list(ROW_KEY)).to_pylist()}
        keep = [tuple(r[k] for k in ROW_KEY) not in keys for r in old.select(list(ROW_KEY)).to_pylist()]
        new = pa.concat_tables([old.filter(pa.array(keep, pa.bool_())), new])
    write_table(path, new)
    return new
