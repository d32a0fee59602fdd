"""Results tables as pandas DataFrames: one or many results folders or results tables (a
folder of Parquet parts, or one Parquet file), validated."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from mtbrl.errors import DataError
from mtbrl.fileio import read_parquet
from mtbrl.data.results import ROW_KEY, read_results

TRIAL_COLUMNS = ("experiment", "trial_id", "status", "kind", "method", "distribution", "seed",
                 "wall_s", "stage0_s", "stage1_s")


def _files(paths: tuple, name: str) -> list[Path]:
    if not paths:
        raise DataError(f"no results given: name a results folder or a {name} file")
    # a name ending .parquet is a table (a file, or a folder of parts); anything else is a
    # results folder and stands for its table `name`
    return [Path(p) if Path(p).suffix == ".parquet" else Path(p) / name for p in paths]


def load_results(*paths: str | Path) -> pd.DataFrame:
    """Every row of the given results folders (their metrics.parquet) or results files, in one
    DataFrame; a row loaded twice (the same file given twice) is kept once."""
    frames = [read_results(str(f)).to_pandas() for f in _files(paths, "metrics.parquet")]
    rows = pd.concat(frames, ignore_index=True)
    return rows.drop_duplicates(subset=["experiment", *ROW_KEY], keep="last", ignore_index=True)


def _read_trials(path: Path) -> pd.DataFrame:
    table = read_parquet(path, "trials")
    missing = [c for c in TRIAL_COLUMNS if c not in table.column_names]
    if missing:
        raise DataError(f"{path}: missing column '{missing[0]}'; not an mtbrl trials table")
    return table.to_pandas()


def load_trials(*paths: str | Path) -> pd.DataFrame:
    """One row per trial from the given results folders (their trials.parquet) or trials files."""
    frames = [_read_trials(f) for f in _files(paths, "trials.parquet")]
    trials = pd.concat(frames, ignore_index=True)
    return trials.drop_duplicates(subset=["experiment", "trial_id"], keep="last", ignore_index=True)
