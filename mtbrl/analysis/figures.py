"""The paper's figures from results tables: PNG files drawn with Agg, one panel per distribution,
the mean over seeds with a band of +- one std, and `<name>.legend.json` naming what was drawn.

A figure uses only the runs made for it: a run whose `params` carry overrides the figure does
not vary (e.g. a margin run in the main comparison) is left out; missing curves raise
MissingRunsError rather than drawing an incomplete figure."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from mtbrl.analysis.aggregate import learning_curves, runtime_table, write_runtime
from mtbrl.analysis.load import load_results, load_trials
from mtbrl.data.results import SETTINGS
from mtbrl.errors import ConfigError, DataError
from mtbrl.fileio import atomic_path, write_atomic_text

BASE_PARAMS = {"distribution", "seed", "data_seed", "method"}
MARGIN, MEMBERS, RATE = ("distill.margin", "teachers.reward_ensemble.members",
                         "transfer.sac.policy_target_rate")
CHECKED = ("preset", *SETTINGS)  # the setting columns, named by their dotted keys
PREFER = {RATE: 0.1}  # C.5: the rate the paper's transfer figures use
ORDER = ("AntDir", "AntGoal", "HumanoidDir-M", "HumanoidDir", "UmazeGoal-M", "HalfCheetahVel",
         "WalkerParam")
NAMES = {"full": "full model", "contextual_bcq": "Contextual BCQ", "pearl": "PEARL",
         "no_relabelling": "no transition relabelling", "no_triplet": "no triplet loss",
         "neither": "neither", "mbml_init": "SAC initialised by the multi-task policy",
         "sac_scratch": "SAC from scratch", "sac_variant": "SAC variant (J.2)",
         True: "with reward ensemble", False: "one reward network"}
TRANSFER_VARIES = (MEMBERS, RATE)


class MissingRunsError(DataError):
    """A figure lacks the runs of some of its curves; `missing` lists (distribution, value)."""

    def __init__(self, figure: str, message: str, missing: list | None = None):
        super().__init__(f"figure {figure}: {message}")
        self.figure, self.missing = figure, missing or []


@dataclass(frozen=True)
class Spec:
    """What a figure draws: one curve per value of `series` among the runs of `methods`."""

    name: str
    title: str
    kind: str
    series: str
    values: tuple
    methods: tuple
    varies: tuple = ()
    where: dict = field(default_factory=dict)

    @property
    def x(self) -> str:
        return "env_steps" if self.kind == "transfer" else "epoch"

    def label(self, value) -> str:
        return f"m = {value:g}" if self.series == MARGIN else NAMES.get(value, str(value))

    def describe(self, value) -> str:
        """The value as the results table names it (for error messages)."""
        if self.series == "reward_ensemble":
            return f"{self.label(value)} ({MEMBERS} {'>' if value else '=='} 1)"
        return f"margin {value:g}" if self.series == MARGIN else f"{self.series} {value}"


SPECS = {s.name: s for s in (
    Spec("main_comparison", "Full model vs baselines", "stage2", "method",
         ("full", "contextual_bcq", "pearl"), ("full", "contextual_bcq", "pearl")),
    Spec("ablations", "Ablations", "stage2", "method",
         ("full", "no_relabelling", "no_triplet", "neither"),
         ("full", "no_relabelling", "no_triplet", "neither")),
    Spec("quickstart", "Full model vs Contextual BCQ vs no relabelling and no triplet loss",
         "stage2", "method", ("full", "contextual_bcq", "neither"),
         ("full", "contextual_bcq", "neither")),
    Spec("triplet_margin", "Triplet margin", "stage2", MARGIN, (0.0, 2.0, 4.0, 8.0), ("full",),
         (MARGIN,)),
    Spec("reward_ensemble", "SAC initialised from a model trained with or without the reward "
         "ensemble", "transfer", "reward_ensemble", (True, False), ("mbml_init",), TRANSFER_VARIES,
         {"ablation": ("none", "single_reward_network")}),
    Spec("transfer", "Transfer to unseen tasks", "transfer", "method",
         ("mbml_init", "sac_scratch", "sac_variant"), ("mbml_init", "sac_scratch", "sac_variant"),
         TRANSFER_VARIES, {"reward_ensemble": (True,), "ablation": ("none",)}),
)}
FIGURES = (*SPECS, "runtime")


class Made(dict):
    """make_figures' answer: figure name -> path written; `skipped`: figure name -> why."""

    def __init__(self):
        super().__init__()
        self.skipped: dict[str, str] = {}


def _frame(results) -> pd.DataFrame:
    return results if isinstance(results, pd.DataFrame) else load_results(results)


def _plain(params: str | None, varies: tuple) -> bool:
    return set(json.loads(params or "{}")) <= BASE_PARAMS | set(varies)


def _filter(rows: pd.DataFrame, where: dict) -> pd.DataFrame:
    for column, allowed in where.items():
        allowed = allowed if isinstance(allowed, (list, tuple, set)) else [allowed]
        rows = rows[rows[column].isin(list(allowed))]
    return rows


def select(spec: Spec, rows: pd.DataFrame, where: dict | None = None, only=None) -> pd.DataFrame:
    """The evaluated rows of the runs made for `spec`, one configuration per curve; raises
    MissingRunsError naming every curve (and distribution) without runs."""
    values = tuple(only) if only else spec.values
    rows = rows.assign(reward_ensemble=rows[MEMBERS] > 1)
    rows = rows[(rows["kind"] == spec.kind) & rows["method"].isin(spec.methods)
                & (rows["task_index"] >= 0) & rows["return"].notna()]
    rows = rows[rows["params"].map(lambda p: _plain(p, spec.varies)).astype(bool)]
    rows = _filter(rows, {**spec.where, **(where or {})})
    rows = rows[rows[spec.series].isin(values)]
    dists = _distributions(rows)
    if not dists:
        raise MissingRunsError(spec.name, f"no evaluated {spec.kind} runs of any of: " + ", ".join(
            spec.describe(v) for v in values), [(None, v) for v in values])
    missing = [(d, v) for d in dists for v in values
               if not ((rows["distribution"] == d) & (rows[spec.series] == v)).any()]
    if missing:
        raise MissingRunsError(spec.name, "missing runs of " + "; ".join(
            f"{spec.describe(v)} on {d}" for d, v in missing), missing)
    return _one_config(spec, rows)


def _one_config(spec: Spec, rows: pd.DataFrame) -> pd.DataFrame:
    """Per curve and distribution, keep PREFER's value where runs differ in it; any other
    difference between its runs (say two presets) is an error."""
    groups = []
    for (dist, value), group in rows.groupby(["distribution", spec.series]):
        for column, preferred in PREFER.items():
            if group[column].nunique() > 1 and (group[column] == preferred).any():
                group = group[group[column] == preferred]
        for column in CHECKED:
            seen = sorted(group[column].dropna().unique().tolist())
            if len(seen) > 1 and column != spec.series and not (
                    column == MEMBERS and spec.series == "reward_ensemble"):
                raise DataError(f"figure {spec.name}: runs of {spec.describe(value)} on {dist} "
                                f"differ in {column} {seen}; choose one with "
                                f"where={{'{column}': ...}}")
        groups.append(group)
    return pd.concat(groups)


def _distributions(rows: pd.DataFrame) -> list[str]:
    present = set(rows["distribution"])
    return [d for d in (*ORDER, *sorted(present - set(ORDER))) if d in present]


def _labels(spec: Spec, rows: pd.DataFrame) -> tuple[str, str]:
    """Axis labels with units, read from the rows (gradient steps per epoch, reported episodes)."""
    if spec.kind == "transfer":
        return "environment steps", "average test return (deterministic policy)"
    steps = (rows["gradient_steps"] / (rows["epoch"] + 1)).median()
    xlabel = "epoch" if np.isnan(steps) else f"epoch ({steps:g} gradient steps)"
    row = rows.iloc[0]
    episodes = list(row["episode_returns"] if row["episode_returns"] is not None else [])
    first = next((k for k in range(1, len(episodes) + 1)
                  if np.isclose(np.mean(episodes[k - 1:]), row["return"])), None)
    if first is None:
        return xlabel, "average test return"
    span = f"episode {first}" if first == len(episodes) else f"episodes {first}-{len(episodes)}"
    return xlabel, f"average test return ({span})"


def _spec(name: str) -> Spec:
    if name not in SPECS:
        raise ConfigError(f"figure must be one of {', '.join(SPECS)}, got '{name}'")
    return SPECS[name]


def figure_curves(name: str, results, window: int | None = 30, include_current: bool = True,
                  where: dict | None = None, only=None) -> pd.DataFrame:
    """The curves figure `name` draws: per (distribution, curve, epoch or env step) the mean,
    std, ci95 and n over seeds of the runs made for it."""
    spec = _spec(name)
    rows = select(spec, _frame(results), where, only)
    return learning_curves(rows, ("distribution", spec.series), spec.x, window, include_current)


def plot_figure(name: str, results, out_dir: str | Path, window: int | None = 30,
                include_current: bool = True, where: dict | None = None,
                only=None) -> tuple[Path, list[str]]:
    """Draw figure `name` into out_dir/<name>.png; `where` filters columns (column -> value or
    values), `only` draws a subset of its curves. Returns the path and the legend labels."""
    spec, x = _spec(name), _spec(name).x
    rows = select(spec, _frame(results), where, only)
    curves = learning_curves(rows, ("distribution", spec.series), x, window, include_current)
    xlabel, ylabel = _labels(spec, rows)
    dists, values = _distributions(rows), tuple(only) if only else spec.values
    cols = min(3, len(dists))
    rows_n = -(-len(dists) // cols)
    fig = Figure(figsize=(4.2 * cols + 0.8, 3.2 * rows_n + 0.4), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.subplots(rows_n, cols, squeeze=False)
    for ax in grid.flat[len(dists):]:
        ax.set_visible(False)
    axes = grid.flat[:len(dists)]
    for ax, dist in zip(axes, dists):
        for i, value in enumerate(values):
            c = curves[(curves["distribution"] == dist) & (curves[spec.series] == value)]
            c = c.sort_values(x)
            if c.empty:
                raise DataError(f"figure {name}: no point of {spec.describe(value)} on {dist} left "
                                "after smoothing without the current point (one evaluation only)")
            ax.plot(c[x], c["mean"], color=f"C{i}", label=spec.label(value),
                    marker="o" if len(c) < 15 else None, markersize=3)
            ax.fill_between(c[x], c["mean"] - c["std"], c["mean"] + c["std"], color=f"C{i}",
                            alpha=0.2, linewidth=0)
        ax.set_title(dist)
        ax.set_xlabel(xlabel)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    for ax in grid[:, 0]:
        ax.set_ylabel(ylabel)
    axes[0].legend(fontsize=8)
    seeds = int(curves["n"].max())
    smoothing = f"trailing {window}{'' if include_current else ' previous'}" if window else "none"
    fig.suptitle(f"{spec.title}\nmean ± std over {seeds} seed{'s' * (seeds > 1)}, "
                 f"smoothing: {smoothing}", fontsize=9)
    labels = axes[0].get_legend_handles_labels()[1]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    write_atomic_text(out_dir / f"{name}.legend.json", json.dumps(
        {"figure": name, "labels": labels, "values": list(values), "distributions": dists,
         "xlabel": xlabel, "ylabel": ylabel, "seeds": seeds, "window": window,
         "include_current": include_current}, indent=1))
    return path, labels


def main_comparison(results, out_dir, **kw) -> tuple[Path, list[str]]:
    """Fig. 4: test return against epochs, full model vs Contextual BCQ vs PEARL."""
    return plot_figure("main_comparison", results, out_dir, **kw)


def ablations(results, out_dir, **kw) -> tuple[Path, list[str]]:
    """Fig. 6: the full model vs no relabelling vs no triplet loss vs neither."""
    return plot_figure("ablations", results, out_dir, **kw)


def triplet_margin(results, out_dir, **kw) -> tuple[Path, list[str]]:
    """Fig. 11: the full model with triplet margin m in {0, 2, 4, 8}."""
    return plot_figure("triplet_margin", results, out_dir, **kw)


def reward_ensemble(results, out_dir, **kw) -> tuple[Path, list[str]]:
    """Fig. 12: SAC initialised (mbml_init) by a model trained with vs without the reward
    ensemble, against environment steps."""
    return plot_figure("reward_ensemble", results, out_dir, **kw)


def transfer(results, out_dir, **kw) -> tuple[Path, list[str]]:
    """Fig. 13: SAC initialised by the multi-task policy vs SAC from scratch vs the SAC variant."""
    return plot_figure("transfer", results, out_dir, **kw)


def runtime(results, out_dir) -> tuple[Path, list[str]]:
    """Table 10 as out_dir/runtime.md and runtime.csv from a results folder, a trials.parquet
    file or a trials DataFrame; returns the Markdown path and the methods in the table."""
    trials = results if isinstance(results, pd.DataFrame) else load_trials(results)
    table = runtime_table(trials)
    if table.empty:
        raise MissingRunsError("runtime", "no finished (TERMINATED) trials")
    return write_runtime(table, out_dir)[0], list(dict.fromkeys(table["method"]))


def make_figures(results, out_dir: str | Path, names=None, window: int = 30,
                 include_current: bool = True) -> Made:
    """Every figure in `names` (default all) that the results allow; the answer maps each one
    made to its path, and `answer.skipped` says why the others were not."""
    names = list(FIGURES) if names is None else list(names)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ConfigError(f"unknown figure '{unknown[0]}'; expected one of {', '.join(FIGURES)}")
    rows = _frame(results)
    made = Made()
    for name in names:
        try:
            if name != "runtime":
                made[name] = plot_figure(name, rows, out_dir, window, include_current)[0]
            elif isinstance(results, pd.DataFrame):
                made.skipped[name] = "runtime needs trials.parquet: give a results folder"
            else:
                folder = Path(results) if Path(results).is_dir() else Path(results).parent
                made[name] = runtime(folder, out_dir)[0]
        except DataError as exc:
            made.skipped[name] = str(exc)
    return made
