"""Drawing the figures (Agg, no display): per distribution a learning-curve panel and a panel of
the last evaluation per test task, the tasks ordered by their parameter, both with the random
policy and the zero action (standing still) as labelled references. `figures.plot_figure`,
hence `mtbrl plot` and every notebook, draws through `draw_figure`."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

REFERENCE_STYLE = {"random": {"color": "0.45", "linestyle": "--"},
                   "zero": {"color": "black", "linestyle": ":"}}
LAST_MARKER = "D"


@dataclass
class Drawing:
    """What one figure draws: `curves` (per distribution, series value and x: mean, std, n over
    seeds), `tasks` (per distribution, series value and test task at each run's last evaluation),
    `references` (per distribution, task and policy; may be empty)."""

    series: str
    x: str
    values: tuple
    labels: dict
    distributions: list
    curves: pd.DataFrame
    tasks: pd.DataFrame
    references: pd.DataFrame
    reference_labels: dict
    xlabel: str
    ylabel: str
    task_meaning: dict  # distribution -> what its task parameter is
    title: str
    caption: str
    x_shift: int = 0  # added to x where drawn: 1 draws epoch e (0-based) at e + 1 epochs trained


def task_position(task: str | None, index: int) -> tuple[tuple, str]:
    """Where a test task goes along the per-task axis and its tick label: by value for a
    scalar task, by distance from the origin for a goal position, by index otherwise."""
    value = json.loads(task) if isinstance(task, str) else None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (0, float(value), index), f"{value:.2f}"
    if isinstance(value, list) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value):
        return (0, float(np.hypot(*value)), index), f"({value[0]:.1f}, {value[1]:.1f})"
    return (1, index, index), f"#{index}"


def task_order(tasks: pd.DataFrame, dist: str) -> tuple[list[int], list[str]]:
    """The test tasks of `dist` in `tasks` (task_index, task columns) in drawing order, and
    their tick labels."""
    tasks = tasks[tasks["distribution"] == dist].drop_duplicates("task_index")
    place = {int(t.task_index): task_position(t.task, int(t.task_index)) for t in tasks.itertuples()}
    order = sorted(place, key=lambda i: place[i][0])
    return order, [place[i][1] for i in order]


def _grid(fig: Figure, n: int):
    """Per distribution a pair of axes (curve, tasks); up to two distributions per row."""
    cols = min(2, n)
    rows = -(-n // cols)
    grid = fig.subplots(rows, 2 * cols, squeeze=False, width_ratios=[3, 2] * cols)
    pairs = [(grid[i // cols, 2 * (i % cols)], grid[i // cols, 2 * (i % cols) + 1]) for i in range(n)]
    for i in range(n, rows * cols):
        for ax in grid[i // cols, 2 * (i % cols): 2 * (i % cols) + 2]:
            ax.set_visible(False)
    return pairs


def _reference_means(drawing: Drawing, dist: str) -> dict:
    """Per policy, the mean reference return over the tasks of the distribution's last evaluations."""
    refs = drawing.references
    if refs.empty:
        return {}
    tasks = set(drawing.tasks.loc[drawing.tasks["distribution"] == dist, "task_index"])
    refs = refs[(refs["distribution"] == dist) & refs["task_index"].isin(tasks)]
    return {p: float(g["return"].mean()) for p, g in refs.groupby("policy")}


def _curve_panel(ax, drawing: Drawing, dist: str) -> None:
    x = drawing.x
    for i, value in enumerate(drawing.values):
        c = drawing.curves[(drawing.curves["distribution"] == dist)
                           & (drawing.curves[drawing.series] == value)].sort_values(x)
        at = c[x] + drawing.x_shift
        ax.plot(at, c["mean"], color=f"C{i}", marker="o" if len(c) < 25 else None, markersize=3,
                linewidth=1.5)
        if (c["n"] > 1).any():
            ax.fill_between(at, c["mean"] - c["std"], c["mean"] + c["std"], color=f"C{i}",
                            alpha=0.2, linewidth=0)
        ax.plot(at.iloc[-1:], c["mean"].iloc[-1:], color=f"C{i}", marker=LAST_MARKER,
                markersize=7, markeredgecolor="white", linestyle="none")
    for policy, mean in _reference_means(drawing, dist).items():
        ax.axhline(mean, linewidth=1.2, **REFERENCE_STYLE[policy])
        ax.annotate(f"{drawing.reference_labels[policy]} {mean:.1f}", (1, mean),
                    xycoords=("axes fraction", "data"), xytext=(-3, 2),
                    textcoords="offset points", ha="right", va="bottom", fontsize=7,
                    color=REFERENCE_STYLE[policy]["color"],
                    bbox={"facecolor": "white", "alpha": 0.7, "linewidth": 0, "pad": 0.5})
    ax.set_title(f"{dist}: mean over the test tasks", fontsize=10)
    ax.set_xlabel(drawing.xlabel)
    ax.set_ylabel(drawing.ylabel)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)


def _task_panel(ax, drawing: Drawing, dist: str) -> None:
    tasks = drawing.tasks[drawing.tasks["distribution"] == dist]
    order, ticks = task_order(tasks, dist)
    at = {index: k for k, index in enumerate(order)}
    width = 0.6 / max(len(drawing.values), 1)
    for i, value in enumerate(drawing.values):
        t = tasks[tasks[drawing.series] == value]
        pos = t["task_index"].map(at).to_numpy() + (i - (len(drawing.values) - 1) / 2) * width
        ax.errorbar(pos, t["mean"], yerr=t["std"].where(t["n"] > 1, 0.0), color=f"C{i}",
                    marker=LAST_MARKER, markersize=4, linestyle="none", elinewidth=1, capsize=2)
    refs = drawing.references
    if not refs.empty:
        refs = refs[(refs["distribution"] == dist) & refs["task_index"].isin(at)]
        for policy, g in refs.groupby("policy"):
            g = g.assign(at=g["task_index"].map(at)).sort_values("at")
            ax.plot(g["at"], g["return"], linewidth=1.2, marker="_", markersize=10,
                    **REFERENCE_STYLE[policy])
    ax.set_xticks(range(len(order)), ticks,
                  rotation=45 if len(order) > 4 else 0, fontsize=8)
    ax.set_xlim(-0.6, len(order) - 0.4)
    ax.set_title("last evaluation, per test task", fontsize=10)
    ax.set_xlabel(f"test task ({drawing.task_meaning.get(dist, 'parameter')}), in order")
    ax.grid(alpha=0.3)


def _legend(fig: Figure, drawing: Drawing) -> list[str]:
    handles = [Line2D([], [], color=f"C{i}", marker="o", markersize=3)
               for i in range(len(drawing.values))]
    labels = [drawing.labels[v] for v in drawing.values]
    for policy in (p for p in REFERENCE_STYLE if p in set(drawing.references["policy"])):
        handles.append(Line2D([], [], linewidth=1.2, **REFERENCE_STYLE[policy]))
        labels.append(drawing.reference_labels[policy])
    handles.append(Line2D([], [], color="0.3", marker=LAST_MARKER, linestyle="none"))
    labels.append("last evaluation (the final table)")
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 3), fontsize=8,
               frameon=False)
    return labels


def draw_figure(drawing: Drawing) -> tuple[Figure, list[str]]:
    """The figure of `drawing` and its legend labels (curves first, then the references)."""
    n = len(drawing.distributions)
    cols = min(2, n)
    rows = -(-n // cols)
    fig = Figure(figsize=(7.6 * cols, 3.6 * rows + 1.4), layout="constrained")
    FigureCanvasAgg(fig)
    for dist, (curve_ax, task_ax) in zip(drawing.distributions, _grid(fig, n)):
        _curve_panel(curve_ax, drawing, dist)
        _task_panel(task_ax, drawing, dist)
    labels = _legend(fig, drawing)
    fig.suptitle(f"{drawing.title}\n{drawing.caption}", fontsize=9)
    return fig, labels
