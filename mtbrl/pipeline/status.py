"""`mtbrl status DIR`: trial counts by state and the best trials so far, from trials.parquet.

A trial the table records as RUNNING or PENDING is shown as INTERRUPTED when no live driver
holds the experiment's lock (the driver was killed or stopped), and the trials Tune had not
created yet are counted as "not started" (the sweep's size is in sweep.json).
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

from mtbrl.errors import DataError
from mtbrl.fileio import is_locked, read_parquet

LIVE_STATES = ("RUNNING", "PENDING", "PAUSED")


def read_trials(directory: str | Path) -> list[dict]:
    path = Path(directory) / "trials.parquet"
    if not path.exists():
        raise DataError(f"{path}: no trials table; is {directory} the results folder of a sweep?")
    return read_parquet(path, "trials").to_pylist()


def driver_alive(directory: str | Path) -> bool:
    """True while a sweep driver runs on this results folder (it holds the lock)."""
    from mtbrl.pipeline.sweep import LOCK_FILE

    return is_locked(Path(directory) / LOCK_FILE)


def trial_states(directory: str | Path) -> list[dict]:
    """The rows of trials.parquet, with RUNNING/PENDING trials of a dead driver as INTERRUPTED."""
    trials = read_trials(directory)
    if not driver_alive(directory):
        for t in trials:
            if t["status"] in LIVE_STATES:
                t["status"] = "INTERRUPTED"
    return trials


def sweep_size(directory: str | Path) -> int | None:
    """How many trials the sweep has in all: recorded by the driver in sweep.json (or, from an
    older driver, counted from the sweep file it names); None when neither can be read."""
    from mtbrl.errors import MtbrlError
    from mtbrl.pipeline.sweep import load_sweep

    try:
        info = json.loads((Path(directory) / "sweep.json").read_text())
        return int(info["trials"]) if "trials" in info else load_sweep(info["path"]).n_trials
    except (OSError, ValueError, KeyError, TypeError, MtbrlError):
        return None


def print_status(directory: str | Path, top: int = 5) -> None:
    trials = trial_states(directory)
    counts = Counter(t["status"] for t in trials)
    total = max(sweep_size(directory) or 0, len(trials))
    parts = [f"{n} {s.lower()}" for s, n in sorted(counts.items())]
    if total > len(trials):
        parts.append(f"{total - len(trials)} not started")
    print(f"{Path(directory).name}: {total} trials — " + ", ".join(parts))
    ranked = sorted((t for t in trials if t.get("final_return") is not None),
                    key=lambda t: t["final_return"], reverse=True)[:top]
    if ranked:
        print(f"{'trial':<48} {'status':<11} {'epochs':>6} {'final':>9} {'smoothed':>9}")
        for t in ranked:
            print(f"{t['trial_id']:<48} {t['status']:<11} {t['epochs_done'] or 0:>6} "
                  f"{t['final_return']:>9.1f} {_num(t.get('smoothed_return')):>9}")
    for t in trials:
        if t["status"] == "ERROR":
            print(f"error in {t['trial_id']}: {t.get('error')} ({json.loads(t['params'])})")
    if not driver_alive(directory) and any(t["status"] == "INTERRUPTED" for t in trials):
        print(f"no sweep is running on {directory}; `mtbrl resume {directory}` continues it")


def _num(value) -> str:
    return "-" if value is None else f"{value:.1f}"
