"""The rows one run contributes to a results table (schema and storage: mtbrl.data.results).

`identity` gives the columns every row of one run repeats (who made it, with which settings,
from which artifacts); `epoch_rows` the rows of one stage-2 epoch.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any, Iterable

import pyarrow as pa
import pyarrow.parquet as pq

from mtbrl import __version__
from mtbrl.data.results import (COLUMNS, FLUSH_UNITS, METRIC_COLUMNS, ROW_KEY, SCHEMA,  # noqa: F401
                                ResultsWriter, compact, new_parts, prepare, read_results,
                                results_schema, setting_keys, setting_values, to_table)
from mtbrl.fileio import atomic_path
from mtbrl.methods import ablation_of, relabels

STAGE2_SECTIONS = ("distribution", "method", "seed", "data_seed", "n_train_tasks", "env", "collect",
                   "teachers", "distill", "contextual_bcq", "pearl", "stage2", "evaluation")


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=5, cwd=Path(__file__).parent)
        return out.stdout.strip() if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        return ""


def ablation(cfg) -> str:
    """The `ablation` column: the variant's (mtbrl/methods.py), with "single_reward_network"
    where a relabelling variant's reward ensemble has one member."""
    name = ablation_of(cfg.method)
    if cfg.teachers.reward_ensemble.members == 1 and relabels(cfg.method):
        name = "single_reward_network" if name == "none" else f"{name}+single_reward_network"
    return name


def identity(cfg, experiment: str, trial_id: str, params: dict | None = None,
             stage_times: tuple[float, float] = (0.0, 0.0), artifacts: dict | None = None,
             settings: Iterable[str] = ()) -> dict:
    """The identity, setting and provenance columns of every row of one run; `settings`: the
    dotted keys its sweep varies (columns beside data.results.SETTINGS)."""
    return {
        "experiment": experiment, "trial_id": trial_id, "method": cfg.method,
        "ablation": ablation(cfg), "distribution": cfg.distribution, "preset": cfg.preset,
        "seed": cfg.seed, "data_seed": cfg.data_seed,
        **setting_values(cfg, setting_keys(settings)),
        "params": json.dumps(params or {}, sort_keys=True, default=str),
        "package_version": __version__, "git_commit": git_commit(),
        "config_hash": cfg.section_hash(*STAGE2_SECTIONS, "transfer"),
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


def write_table(path: str | Path, table: pa.Table) -> None:
    """One table as one Parquet file, atomically (hand-made tables, tests)."""
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
