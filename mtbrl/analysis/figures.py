"""The paper's figures from results tables: PNG files drawn with Agg (`draw.py`), per
distribution the learning curve (mean over seeds, a band of +- one std where there are several
seeds) and the last evaluation per test task, the random policy and the zero action as labelled
reference lines, and `<name>.legend.json` naming what was drawn.

A figure uses only the runs made for it: a run whose `params` carry overrides the figure does
not vary (e.g. a margin run in the main comparison) is left out; missing curves raise
MissingRunsError rather than drawing an incomplete figure."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from mtbrl.analysis.aggregate import RUN, learning_curves, runtime_table, write_runtime
from mtbrl.analysis.captions import axis_labels, caption, last_rows
from mtbrl.analysis.draw import Drawing, draw_figure, task_order
from mtbrl.analysis.load import load_results, load_trials
from mtbrl.data.results import SETTINGS
from mtbrl.errors import ConfigError, DataError
from mtbrl.fileio import atomic_path, write_atomic_text
from mtbrl.methods import DISTILL_METHODS, DISTILL_VARIANTS

BASE_PARAMS = {"distribution", "seed", "data_seed", "method"}
MARGIN, MEMBERS, RATE = ("distill.margin", "teachers.reward_ensemble.members",
                         "transfer.sac.policy_target_rate")
CHECKED = ("preset", *SETTINGS)  # the setting columns, named by their dotted keys
PREFER = {RATE: 0.1}  # C.5: the rate the paper's transfer figures use
ORDER = ("AntDir", "AntGoal", "HumanoidDir-M", "HumanoidDir", "UmazeGoal-M", "HalfCheetahVel",
         "WalkerParam")
NAMES = {**{name: v.label for name, v in DISTILL_VARIANTS.items()},
         "contextual_bcq": "Contextual BCQ", "pearl": "PEARL",
         "mbml_init": "SAC initialised by the multi-task policy",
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

    @property
    def smoothed(self) -> bool:
        """Transfer curves are drawn unsmoothed, as the official transfer plots were."""
        return self.kind != "transfer"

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
    Spec("ablations", "Ablations", "stage2", "method", DISTILL_METHODS, DISTILL_METHODS),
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
FIGURES = (*SPECS, "single_task_bcq", "runtime")  # appendix G: analysis/single_task.py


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


def _spec(name: str) -> Spec:
    if name not in SPECS:
        raise ConfigError(f"figure must be one of {', '.join(SPECS)}, got '{name}'")
    return SPECS[name]


def resolve_window(spec: Spec, rows: pd.DataFrame, window: int | str | None = "auto") -> int | None:
    """The smoothing window of figure `spec` over `rows`: None (no smoothing) for transfer
    figures and for window None or 0; "auto" adapts it to the evaluations per run: a tenth
    of them, at most 30 (the official plots' window), none below 2."""
    if not spec.smoothed or not window:
        return None
    if window == "auto":
        evaluations = int(rows.groupby("trial_id")[spec.x].nunique().max())
        window = min(30, evaluations // 10)
        return window if window >= 2 else None
    if isinstance(window, bool) or not isinstance(window, int) or window < 1:
        raise ConfigError(f"smoothing window must be a positive integer, 0, None or 'auto', "
                          f"got {window!r}")
    return window


def figure_curves(name: str, results, window: int | str | None = "auto",
                  include_current: bool = True, where: dict | None = None,
                  only=None) -> pd.DataFrame:
    """The curves figure `name` draws: per (distribution, curve, epoch or env step) the mean,
    std, ci95 and n over seeds of the runs made for it; each run's last evaluation unsmoothed."""
    spec = _spec(name)
    rows = select(spec, _frame(results), where, only)
    return learning_curves(rows, ("distribution", spec.series), spec.x,
                           resolve_window(spec, rows, window), include_current, keep_last=True)


def figure_tasks(name: str, results, where: dict | None = None, only=None) -> pd.DataFrame:
    """The per-test-task panel of figure `name`: per (distribution, curve, test task) the mean,
    std and n over seeds of the return at each run's last evaluation."""
    spec = _spec(name)
    return _task_stats(spec, select(spec, _frame(results), where, only))


def _task_stats(spec: Spec, rows: pd.DataFrame) -> pd.DataFrame:
    keys = ["distribution", spec.series, "task_index", "task"]
    per_run = (last_rows(rows, spec.x).groupby([*keys, *RUN], dropna=False)["return"].mean()
               .reset_index())
    stats = per_run.groupby(keys, dropna=False)["return"].agg(["mean", "std", "size"]).reset_index()
    stats["std"] = stats["std"].where(stats["size"] > 1, 0.0)
    return stats.rename(columns={"size": "n"})


def _folder(results) -> Path | None:
    """The results folder that `results` names (None for a DataFrame)."""
    if isinstance(results, pd.DataFrame):
        return None
    return Path(results) if Path(results).is_dir() else Path(results).parent


def _references(rows: pd.DataFrame, folder: Path | None, references) -> pd.DataFrame:
    """Reference returns for the evaluated tasks of `rows`: `references` as given, else those
    of the results folder (computed and stored there when missing), else none."""
    from mtbrl.pipeline.references import SCHEMA, ensure_references

    if references is not None:
        return references
    return SCHEMA.empty_table().to_pandas() if folder is None else ensure_references(folder, rows)


def plot_figure(name: str, results, out_dir: str | Path, window: int | str | None = "auto",
                include_current: bool = True, where: dict | None = None, only=None,
                references: pd.DataFrame | None = None) -> tuple[Path, list[str]]:
    """Draw figure `name` into out_dir/<name>.png; `where` filters columns (column -> value or
    values), `only` draws a subset of its curves; `references` (pipeline.references' table)
    defaults to the results folder's. Returns the path and the legend labels."""
    return _plot(name, _frame(results), _folder(results), out_dir, window, include_current,
                 where, only, references)


def _plot(name: str, rows: pd.DataFrame, folder: Path | None, out_dir: str | Path, window,
          include_current: bool, where: dict | None, only, references) -> tuple[Path, list[str]]:
    from mtbrl.envs import get_distribution
    from mtbrl.pipeline.references import POLICIES

    spec = _spec(name)
    rows = select(spec, rows, where, only)
    window = resolve_window(spec, rows, window)
    curves = learning_curves(rows, ("distribution", spec.series), spec.x, window,
                             include_current, keep_last=True)
    dists, values = _distributions(rows), tuple(only) if only else spec.values
    for dist in dists:
        for value in values:
            if curves[(curves["distribution"] == dist) & (curves[spec.series] == value)].empty:
                raise DataError(f"figure {name}: no point of {spec.describe(value)} on {dist} "
                                "left after smoothing without the current point (one evaluation "
                                "only)")
    xlabel, ylabel = axis_labels(spec.kind, rows)
    seeds = int(curves["n"].max())
    last = curves.sort_values(spec.x).groupby(["distribution", spec.series]).tail(1)
    refs = _references(rows, folder, references)
    drawing = Drawing(spec.series, spec.x, values, {v: spec.label(v) for v in values}, dists,
                      curves, _task_stats(spec, rows), refs, POLICIES, xlabel, ylabel,
                      {d: get_distribution(d).task_meaning for d in dists}, spec.title,
                      caption(spec.kind, rows, (int(last["n"].min()), seeds), window,
                              include_current),
                      x_shift=1 if spec.x == "epoch" else 0)
    fig, labels = draw_figure(drawing)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    write_atomic_text(out_dir / f"{name}.legend.json", json.dumps(
        {"figure": name, "labels": labels[:len(values)], "values": list(values),
         "distributions": dists, "xlabel": xlabel, "ylabel": ylabel, "seeds": seeds,
         "window": window, "include_current": include_current,
         "references": sorted(set(refs["policy"])), "caption": drawing.caption,
         "task_order": {d: task_order(drawing.tasks, d)[0] for d in dists},
         "last": {f"{r.distribution}/{r[spec.series]}": float(r["mean"])
                  for _, r in last.iterrows()}}, indent=1, default=str))
    return path, labels[:len(values)]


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


def make_figures(results, out_dir: str | Path, names=None, window: int | str | None = "auto",
                 include_current: bool = True) -> Made:
    """Every figure in `names` (default all) that the results allow; the answer maps each one
    made to its path, and `answer.skipped` says why the others were not."""
    names = list(FIGURES) if names is None else list(names)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ConfigError(f"unknown figure '{unknown[0]}'; expected one of {', '.join(FIGURES)}")
    rows, folder = _frame(results), _folder(results)
    made = Made()
    for name in names:
        try:
            if name == "single_task_bcq":
                from mtbrl.analysis.single_task import plot_single_task

                made[name] = plot_single_task(rows, out_dir, folder)
            elif name != "runtime":
                made[name] = _plot(name, rows, folder, out_dir, window, include_current, None,
                                   None, None)[0]
            elif folder is None:
                made.skipped[name] = "runtime needs trials.parquet: give a results folder"
            else:
                made[name] = runtime(folder, out_dir)[0]
        except DataError as exc:
            made.skipped[name] = str(exc)
    return made
