"""`mtbrl status DIR`: trial counts by state and the best trials so far, from trials.parquet."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

from mtbrl.errors import DataError
from mtbrl.fileio import read_parquet


def read_trials(directory: str | Path) -> list[dict]:
    path = Path(directory) / "trials.parquet"
    if not path.exists():
        raise DataError(f"{path}: no trials table; is {directory} the results folder of a sweep?")
    return read_parquet(path, "trials").to_pylist()


def print_status(directory: str | Path, top: int = 5) -> None:
    trials = read_trials(directory)
    counts = Counter(t["status"] for t in trials)
    print(f"{Path(directory).name}: {len(trials)} trials — " +
          ", ".join(f"{n} {s.lower()}" for s, n in sorted(counts.items())))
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


def _num(value) -> str:
    return "-" if value is None else f"{value:.1f}"
