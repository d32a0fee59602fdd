"""What a figure says in words, read from its rows: axis labels with units, the spread and the
smoothing drawn, and the evaluation protocol (interval, episodes reported, test tasks) of the
evaluations before the last and of the last one."""

from __future__ import annotations

import numpy as np
import pandas as pd


def _reported(row) -> tuple[int, int] | None:
    """(first reported episode, episodes) of an evaluated row: the span of its episode_returns
    whose mean is its return (Alg. 5 reports episodes report_from..episodes)."""
    episodes = list(row["episode_returns"]) if row["episode_returns"] is not None else []
    first = next((k for k in range(1, len(episodes) + 1)
                  if np.isclose(np.mean(episodes[k - 1:]), row["return"])), None)
    return None if first is None else (first, len(episodes))


def _span(reported: tuple[int, int]) -> str:
    first, n = reported
    return f"episode {first}" if first == n else f"episodes {first}-{n}"


def last_rows(rows: pd.DataFrame, x: str) -> pd.DataFrame:
    """The rows of each run's last evaluation (per trial and method) along `x`."""
    last = rows.groupby(["trial_id", "method"])[x].transform("max")
    return rows[rows[x] == last]


def axis_labels(kind: str, rows: pd.DataFrame) -> tuple[str, str]:
    """Axis labels with units, read from the rows (gradient steps per epoch, reported episodes
    of the last evaluation: the protocol of the final table)."""
    if kind == "transfer":
        return "environment steps", "average test return (deterministic policy)"
    steps = (rows["gradient_steps"] / (rows["epoch"] + 1)).median()
    xlabel = ("epochs trained" if np.isnan(steps)
              else f"epochs trained ({steps:g} gradient steps each)")
    reported = _reported(last_rows(rows, "epoch").iloc[0])
    return xlabel, "average test return" + (f" ({_span(reported)})" if reported else "")


def protocol(kind: str, rows: pd.DataFrame) -> str:
    """How the curves were evaluated, read from the rows: the interval, and the episodes and
    test tasks of the evaluations before the last and of the last one."""
    if kind == "transfer":
        steps = np.diff(sorted(rows["env_steps"].unique()))
        every = f"every {int(np.median(steps)):,} environment steps" if len(steps) else "once"
        return f"evaluated {every}, the deterministic policy"
    points = rows.groupby(["trial_id", "epoch"]).agg(tasks=("task_index", "nunique"),
                                                    row=("return", "idxmax")).reset_index()
    points["last"] = points["epoch"] == points.groupby("trial_id")["epoch"].transform("max")

    def describe(part: pd.DataFrame) -> str:
        reported = _reported(rows.loc[part["row"].iloc[0]])
        tasks = int(part["tasks"].max())
        what = f"{_span(reported)} of {reported[1]}" if reported else "the reported episodes"
        return f"{what} on {tasks} test task{'s' * (tasks > 1)}"

    final = describe(points[points["last"]])
    before = points[~points["last"]]
    if before.empty:
        return f"evaluated after the last epoch: {final}"
    every = int(np.median(np.diff(sorted(points["epoch"].unique())))) if len(points) > 1 else 1
    if describe(before) == final:
        return f"evaluated every {every} epoch{'s' * (every > 1)}: {final}"
    return (f"evaluated every {every} epoch{'s' * (every > 1)}: {describe(before)}; "
            f"after the last epoch: {final}")


def caption(kind: str, rows: pd.DataFrame, seeds: tuple[int, int], window: int | None,
            include_current: bool) -> str:
    """The figure's caption: the spread drawn (`seeds`: the fewest and most seeds of a curve's
    last point), the smoothing, the evaluation protocol."""
    fewest, most = seeds
    count = f"{fewest}-{most}" if fewest != most else f"{most}"
    spread = (f"mean ± std across {count} seeds (band)" if most > 1
              else "1 seed (no band: add seeds for the spread)")
    smoothing = ("smoothing: none" if window is None else
                 f"smoothing: trailing mean of {window} evaluations"
                 f"{' before each' if not include_current else ''}, the last one unsmoothed")
    return f"{spread}; {smoothing}\n{protocol(kind, rows)}"
