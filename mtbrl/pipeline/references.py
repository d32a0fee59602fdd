"""What every table and figure needs beside the learners: the return of the uniform random
policy and of the zero action (standing still: what a policy that learnt nothing does) on each
evaluation task, at the evaluation's episode length.

A results folder keeps them in `references.parquet` (one row per distribution, split, horizon,
task and policy; written atomically, merged with what is there), made from the tasks its
results evaluated: `ensure_references(folder)` computes only the missing ones, so the quickstart's
table and every `mtbrl plot` of the folder draw the same numbers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from mtbrl.fileio import atomic_path, read_folder_table

FILE = "references.parquet"
POLICIES = {"random": "random policy", "zero": "zero action (standing still)"}
KEY = ("distribution", "split", "horizon", "task_index", "policy")
SCHEMA = pa.schema([("distribution", pa.string()), ("split", pa.string()),
                    ("horizon", pa.int64()), ("task_index", pa.int64()), ("task", pa.string()),
                    ("policy", pa.string()), ("episodes", pa.int64()), ("seed", pa.int64()),
                    ("return", pa.float64())])


def reference_returns(distribution: str, tasks: list, policy: str = "random", episodes: int = 1,
                      seed: int = 0, horizon: int | None = None, first_index: int = 0) -> list[float]:
    """Per task, the mean return of `episodes` episodes of uniform random actions (`random`) or
    of the zero action (`zero`); task i (counted from `first_index`) is seeded seed + i."""
    from mtbrl.algos.online import rollout
    from mtbrl.envs import make_env

    if policy not in POLICIES:
        raise ValueError(f"reference policy must be 'random' or 'zero', got {policy!r}")
    out = []
    for i, task in enumerate(tasks, first_index):
        env = make_env(distribution, task=task, horizon=horizon)
        env.action_space.seed(seed + i)
        act = ((lambda o, e=env: e.action_space.sample()) if policy == "random"
               else (lambda o, e=env: np.zeros(e.action_space.shape, e.action_space.dtype)))
        out.append(float(np.mean(rollout(env, act, episodes, seed=seed + i))))
    return out


def read_references(folder: str | Path) -> pd.DataFrame:
    """The folder's reference returns (no rows when it has none yet)."""
    return read_folder_table(Path(folder) / FILE, SCHEMA, "references")


def write_references(folder: str | Path, rows: pd.DataFrame) -> pd.DataFrame:
    """Merge `rows` into the folder's table (a row with the same KEY is replaced); atomic."""
    merged = pd.concat([read_references(folder), rows[list(SCHEMA.names)]], ignore_index=True)
    merged = merged.drop_duplicates(subset=list(KEY), keep="last").sort_values(list(KEY))
    with atomic_path(Path(folder) / FILE) as tmp:
        pq.write_table(pa.Table.from_pandas(merged, schema=SCHEMA, preserve_index=False), tmp)
    return merged.reset_index(drop=True)


def recorded_horizons(folder: str | Path | None) -> dict[str, int | None]:
    """Trial name -> its evaluation's `horizon` setting as the folder's sweep.json recorded it
    when the sweep started (None: the distribution's own); empty without such a record."""
    from mtbrl.pipeline.sweep_record import recorded_configs, record_path

    info = record_path(folder) if folder is not None else None
    if info is None or not info.exists():
        return {}
    configs = recorded_configs(json.loads(info.read_text())) or {}
    return {name: (cfg.get("evaluation") or {}).get("horizon") for name, cfg in configs.items()}


def episode_horizon(folder: str | Path | None, preset: str, distribution: str,
                    params: str | None) -> int:
    """The evaluation's episode length of a run that sweep.json has no config of (a sweep
    started before configs were recorded, or rows from elsewhere): its preset, the sweep's `set`
    (when the folder's sweep.json names a sweep file that still exists) and its overrides
    (`params`)."""
    from mtbrl.config import load_preset
    from mtbrl.envs import get_distribution
    from mtbrl.pipeline.sweep_record import record_path

    cfg = load_preset(preset, distribution)
    info = record_path(folder) if folder is not None else None
    if info is not None and info.exists():
        from mtbrl.pipeline.sweep import load_sweep

        sweep = Path(json.loads(info.read_text()).get("path", ""))
        if sweep.is_file():
            cfg = cfg.replace(load_sweep(sweep).set, where=str(sweep))
    cfg = cfg.replace(json.loads(params or "{}"), where="results column params")
    return int(cfg.evaluation.horizon or get_distribution(distribution).horizon)


def evaluated_tasks(rows: pd.DataFrame, folder: str | Path | None = None) -> pd.DataFrame:
    """One row per (distribution, split, horizon, task_index, task) that `rows` evaluated; a
    trial's horizon is the one sweep.json recorded for it (written as the sweep last started;
    a resume refuses a file that gives its trials other settings), else what the sweep file
    and the row's `params` give now. Rows without a `trial_id` (hand-made ones) take the latter."""
    from mtbrl.envs import get_distribution

    rows = rows[(rows["task_index"] >= 0) & rows["task"].notna()]
    recorded = recorded_horizons(folder)
    columns = ["trial_id", "preset", "distribution", "params"]
    # missing values as None (NaN != NaN would make every such row a key of its own)
    keys = [tuple(None if pd.isna(v) else v for v in k)
            for k in zip(*(rows[c] if c in rows else [None] * len(rows) for c in columns))]
    horizons, unrecorded = {}, {}
    for key in dict.fromkeys(keys):
        trial, preset, distribution, params = key
        if trial in recorded:
            h = recorded[trial] or get_distribution(distribution).horizon
        else:
            if key[1:] not in unrecorded:
                unrecorded[key[1:]] = episode_horizon(folder, preset, distribution, params)
            h = unrecorded[key[1:]]
        horizons[key] = int(h)
    rows = rows.assign(horizon=[horizons[k] for k in keys])
    return rows.drop_duplicates(["distribution", "split", "horizon", "task_index"])[
        ["distribution", "split", "horizon", "task_index", "task"]].reset_index(drop=True)


def compute_references(tasks: pd.DataFrame, episodes: int = 1, seed: int = 0) -> pd.DataFrame:
    """Both reference policies on every task of `tasks` (evaluated_tasks' columns)."""
    out = []
    for t in tasks.itertuples():
        for policy in POLICIES:
            ret = reference_returns(t.distribution, [json.loads(t.task)], policy, episodes, seed,
                                    int(t.horizon), first_index=int(t.task_index))[0]
            out.append({"distribution": t.distribution, "split": t.split, "horizon": t.horizon,
                        "task_index": t.task_index, "task": t.task, "policy": policy,
                        "episodes": episodes, "seed": seed, "return": ret})
    return pd.DataFrame(out, columns=SCHEMA.names)


def ensure_references(folder: str | Path, rows: pd.DataFrame) -> pd.DataFrame:
    """The reference returns of every task that `rows` (the folder's results) evaluated,
    computing (and storing in folder/references.parquet) only those not there yet."""
    stored = read_references(folder)
    tasks = evaluated_tasks(rows, folder)
    keys = list(KEY[:-1])
    have = set(zip(*(stored[c] for c in keys)))
    todo = tasks[[k not in have for k in zip(*(tasks[c] for c in keys))]]
    if not todo.empty:
        stored = write_references(folder, compute_references(todo))
    return tasks[keys].merge(stored, on=keys)[list(SCHEMA.names)]
