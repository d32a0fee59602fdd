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
NAMED = ("distribution", "method", "seed")  # what a trial's name spells out (trials.trial_name)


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
    from mtbrl.pipeline.sweep_record import record_path

    try:
        info = json.loads(record_path(directory).read_text())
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
        shown = varying(trials)
        print(f"{'trial':<48} {'status':<11} {'epochs':>6} {'final':>9} {'smoothed':>9}"
              + ("  settings" if shown else ""))
        for t in ranked:
            print(f"{t['trial_id']:<48} {t['status']:<11} {t['epochs_done'] or 0:>6} "
                  f"{t['final_return']:>9.1f} {_num(t.get('smoothed_return')):>9}"
                  + (f"  {_settings(t, shown)}" if shown else ""))
    for t in trials:
        if t["status"] == "ERROR":
            print(f"error in {t['trial_id']}: {t.get('error')} ({json.loads(t['params'])})")
    if not driver_alive(directory) and any(t["status"] == "INTERRUPTED" for t in trials):
        print(f"no sweep is running on {directory}; `mtbrl resume {directory}` continues it")


def varying(trials: list[dict]) -> list[str]:
    """The trials' parameters that differ between them and that their names do not spell out
    (a name gives the distribution, the method and the seed): e.g. the data seed."""
    params = [_params(t) for t in trials]
    keys = sorted({k for p in params for k in p} - set(NAMED))
    return [k for k in keys if len({json.dumps(p.get(k), sort_keys=True) for p in params}) > 1]


def _params(trial: dict) -> dict:
    try:
        return json.loads(trial.get("params") or "{}")
    except ValueError:
        return {}


def _settings(trial: dict, keys: list[str]) -> str:
    params = _params(trial)
    return " ".join(f"{k}={json.dumps(params.get(k))}" for k in keys)


def _num(value) -> str:
    return "-" if value is None else f"{value:.1f}"
