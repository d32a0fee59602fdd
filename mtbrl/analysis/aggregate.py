"""Learning curves across seeds (mean, std, 95% CI, n), trailing smoothing, and Table 10."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from mtbrl.fileio import atomic_path, write_atomic_text

RUN = ("seed", "data_seed")  # one run of a configuration: its stage-2 seed and its data seed
BY = ("distribution", "method")
METHODS = ("full", "contextual_bcq", "pearl", "no_relabelling", "no_triplet", "neither",
           "single_task_bcq")  # Table 10's row order


def method_order(method: str) -> int:
    """Where `method` goes in a table: METHODS' order, any other method after them."""
    return METHODS.index(method) if method in METHODS else len(METHODS)


def _t_central(t: float, df: int) -> float:
    """P(|T| < t) for Student's t with integer `df` (Abramowitz & Stegun 26.7.3-4)."""
    theta = math.atan(t / math.sqrt(df))
    c = math.cos(theta)
    odd = df % 2
    total, term, k = 0.0, (c if odd else 1.0), odd
    while k <= df - 2:
        total += term
        term *= (k + 1) / (k + 2) * c * c
        k += 2
    return 2 / math.pi * (theta + math.sin(theta) * total) if odd else math.sin(theta) * total


def t_quantile(df: int, level: float = 0.95) -> float:
    """The two-sided critical value t with P(|T| < t) = level (12.706 for df=1 at 95%)."""
    lo, hi = 0.0, 1.0
    while _t_central(hi, df) < level:
        lo, hi = hi, 2 * hi
    for _ in range(80):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _t_central(mid, df) < level else (lo, mid)
    return (lo + hi) / 2


def smooth(series: pd.Series, window: int = 30, include_current: bool = True) -> pd.Series:
    """Trailing mean over the last `window` evaluations including the current one; with
    include_current=False the mean of the `window` evaluations before it, as in the official
    plots (the first point then has none and is NaN)."""
    if window < 1:
        raise ValueError(f"smoothing window must be >= 1, got {window}")
    values = series if include_current else series.shift(1)
    return values.rolling(window, min_periods=1).mean()


def evaluated(rows: pd.DataFrame, x: str = "epoch") -> pd.DataFrame:
    """Rows of evaluated epochs (or transfer points): task_index >= 0, a return and an `x`."""
    return rows[(rows["task_index"] >= 0) & rows["return"].notna() & rows[x].notna()]


def per_seed(rows: pd.DataFrame, by=BY, x: str = "epoch", window: int | None = None,
             include_current: bool = True, keep_last: bool = False) -> pd.DataFrame:
    """Per (by..., seed, x): the mean of `return` over the evaluated test tasks (`tasks` of
    them), smoothed along x over each run's evaluations when `window` is given; with
    `keep_last` each run's last evaluation stays as it was (the number a final table reports)."""
    keys = [*by, *RUN]
    curves = (evaluated(rows, x).groupby([*keys, x], dropna=False)["return"]
              .agg(["mean", "size"]).reset_index()
              .rename(columns={"mean": "return", "size": "tasks"}).sort_values([*keys, x]))
    if window is not None:
        raw = curves["return"]
        curves["return"] = curves.groupby(keys, dropna=False)["return"].transform(
            lambda s: smooth(s, window, include_current))
        if keep_last:
            last = curves[x] == curves.groupby(keys, dropna=False)[x].transform("max")
            curves["return"] = curves["return"].where(~last, raw)
    return curves.dropna(subset=["return"]).reset_index(drop=True)


def learning_curves(rows: pd.DataFrame, by=BY, x: str = "epoch", window: int | None = None,
                    include_current: bool = True, keep_last: bool = False) -> pd.DataFrame:
    """Per (by..., x): across seeds the mean, std (n-1), 95% t-interval half-width and n of the
    per-seed task-mean return; one seed gives std 0 and ci95 0."""
    runs = per_seed(rows, by, x, window, include_current, keep_last)
    stats = (runs.groupby([*by, x], dropna=False)["return"].agg(["mean", "std", "size"])
             .reset_index().rename(columns={"size": "n"}))
    stats["std"] = stats["std"].where(stats["n"] > 1, 0.0)
    tq = stats["n"].map(lambda n: t_quantile(n - 1) if n > 1 else 0.0)
    stats["ci95"] = tq * stats["std"] / stats["n"].map(math.sqrt)
    return stats[[*by, x, "mean", "std", "ci95", "n"]]


def transfer_curves(rows: pd.DataFrame, by=BY, window: int | None = None,
                    include_current: bool = True) -> pd.DataFrame:
    """`learning_curves` of the transfer rows against environment steps."""
    transfer = rows[rows["kind"] == "transfer"]
    return learning_curves(transfer, by, "env_steps", window, include_current)


def runtime_table(trials: pd.DataFrame, status=("TERMINATED",)) -> pd.DataFrame:
    """Table 10: per (distribution, kind, method) the mean hours of a trial's own training
    (`wall_h`: stage 2, or the transfer runs) and of the stage 0 and stage 1 artifacts it used,
    and `total_h` = all three (the paper's caption: its times include stages 0-1)."""
    done = trials[trials["status"].isin(status)]
    hours = done.assign(wall_h=done["wall_s"] / 3600, stage0_h=done["stage0_s"] / 3600,
                        stage1_h=done["stage1_s"] / 3600)
    table = hours.groupby(["distribution", "kind", "method"], dropna=False).agg(
        trials=("trial_id", "size"), wall_h=("wall_h", "mean"), stage0_h=("stage0_h", "mean"),
        stage1_h=("stage1_h", "mean")).reset_index()
    table["total_h"] = table["wall_h"] + table["stage0_h"] + table["stage1_h"]
    order = table["method"].map(method_order)
    return table.assign(order=order).sort_values(["kind", "order", "method", "distribution"]).drop(
        columns="order").reset_index(drop=True)


def _cell(value) -> str:
    if isinstance(value, float):
        return "-" if math.isnan(value) else f"{value:.3g}"
    return str(value)


def to_markdown(frame: pd.DataFrame) -> str:
    """A DataFrame as a Markdown table (NaN as "-", floats to 3 significant digits)."""
    lines = ["| " + " | ".join(map(str, frame.columns)) + " |", "|" + "---|" * len(frame.columns)]
    lines += ["| " + " | ".join(map(_cell, row)) + " |" for row in frame.itertuples(index=False)]
    return "\n".join(lines)


def _layout(table: pd.DataFrame, column: str) -> pd.DataFrame:
    """Table 10's layout: a row per method, a column per distribution."""
    names = [m if k == "stage2" else f"{k}: {m}" for k, m in zip(table["kind"], table["method"])]
    wide = table.assign(row=names).pivot_table(index="row", columns="distribution", values=column,
                                               aggfunc="first", sort=False, dropna=False)
    return wide.reset_index().rename(columns={"row": "method"})


def write_runtime(table: pd.DataFrame, out_dir: str | Path) -> tuple[Path, Path]:
    """runtime.md (both Table 10 layouts and the long table) and runtime.csv (the long table)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    md, csv = out_dir / "runtime.md", out_dir / "runtime.csv"
    with atomic_path(csv) as tmp:
        table.to_csv(tmp, index=False)
    write_atomic_text(md, "\n\n".join([
        "# Runtime per experiment (Table 10), hours",
        "## The trial's own training only (stage 2, or the transfer runs)",
        to_markdown(_layout(table, "wall_h")),
        "## Including stage 0 (data collection) and stage 1 (teachers), as in the paper",
        to_markdown(_layout(table, "total_h")),
        "## Every part, mean over the finished trials",
        to_markdown(table),
        "Stage 0 and stage 1 hours are the sums of the per-task times recorded when those "
        "artifacts were made; every trial on the same data shares them.",
    ]) + "\n")
    return md, csv
