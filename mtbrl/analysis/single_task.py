"""Appendix G: does a distribution need task inference at all? One training task's BCQ teacher
run as it is on the unseen tasks (`single_task_bcq`, stage-2 rows) against SAC trained from
scratch on each unseen task (`sac_scratch`, transfer rows at their last env step), from a
results folder of `tune_configs/single_task_bcq.yaml`.

`single_task_table` gives per distribution and test task the mean and std over seeds of both;
`plot_single_task` draws them as bars per test task (the random policy and the zero action as
reference ticks) into single_task_bcq.png and writes the summary table (mean +- std over the
test tasks, as the appendix reports it, beside the paper's numbers) as single_task_bcq.md/.csv.
"""

from __future__ import annotations

import json
from itertools import product
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from mtbrl.analysis.aggregate import to_markdown
from mtbrl.analysis.captions import last_rows
from mtbrl.analysis.draw import REFERENCE_STYLE, task_order
from mtbrl.errors import DataError
from mtbrl.fileio import atomic_path, write_atomic_text

NAME = "single_task_bcq"
# what each bar is: (kind, method column, x of its last evaluation, label)
BARS = {"single_task_bcq": ("stage2", "single_task_bcq", "epoch",
                            "single-task BCQ (one training task's teacher)"),
        "sac_scratch": ("transfer", "sac_scratch", "env_steps", "SAC trained on each test task")}
# appendix G, HumanoidDir: mean +- std over the test tasks
PAPER = {"HumanoidDir": {"single_task_bcq": (993.0, 33.0), "sac_scratch": (988.0, 19.0)}}


def _last(rows: pd.DataFrame, bar: str) -> pd.DataFrame:
    kind, method, x, _ = BARS[bar]
    part = rows[(rows["kind"] == kind) & (rows["method"] == method) & (rows["task_index"] >= 0)
                & rows["return"].notna()]
    return last_rows(part, x).assign(bar=bar) if not part.empty else part.assign(bar=bar)


def single_task_rows(rows: pd.DataFrame) -> pd.DataFrame:
    """Each bar's rows at its runs' last evaluation (column `bar`), on the test tasks that have
    both bars. Raises DataError when none has both, or when a distribution's runs mix presets
    or splits (both bars must be one comparison)."""
    parts = {bar: _last(rows, bar) for bar in BARS}
    both = sorted(set(parts["single_task_bcq"]["distribution"])
                  & set(parts["sac_scratch"]["distribution"]))
    if not both:
        have = {bar: sorted(set(p["distribution"])) for bar, p in parts.items()}
        raise DataError(f"figure {NAME}: needs stage2 runs of single_task_bcq and transfer runs "
                        f"of sac_scratch on one distribution; found {have}")
    rows = pd.concat([p[p["distribution"].isin(both)] for p in parts.values()])
    # like for like: only the test tasks both bars were run on
    pairs = rows.groupby(["distribution", "split", "task_index"])["bar"].transform("nunique")
    rows = rows[pairs == len(BARS)]
    if rows.empty:
        raise DataError(f"figure {NAME}: the single_task_bcq and sac_scratch runs share no "
                        "evaluated task")
    for dist, group in rows.groupby("distribution"):
        for column in ("preset", "split"):
            seen = sorted(group[column].unique())
            if len(seen) > 1:
                raise DataError(f"figure {NAME}: the runs on {dist} mix {column}s {seen}; "
                                "keep one in the results folder")
    return rows


def single_task_table(rows: pd.DataFrame) -> pd.DataFrame:
    """Per (distribution, bar, test task): mean, std and n over seeds of the last return."""
    return _table(single_task_rows(rows))


def _table(rows: pd.DataFrame) -> pd.DataFrame:
    """single_task_table of rows single_task_rows already selected."""
    keys = ["distribution", "bar", "split", "task_index", "task"]
    per_seed = rows.groupby([*keys, "seed"], dropna=False)["return"].mean().reset_index()
    stats = per_seed.groupby(keys, dropna=False)["return"].agg(["mean", "std", "size"]).reset_index()
    stats["std"] = stats["std"].where(stats["size"] > 1, 0.0)
    return stats.rename(columns={"size": "n"})


def summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per distribution and bar: mean +- std over the test tasks (of the seed means), and the
    paper's numbers where appendix G gives them."""
    out = []
    for dist, bar in product(dict.fromkeys(table["distribution"]), BARS):
        group = table[(table["distribution"] == dist) & (table["bar"] == bar)]
        paper = PAPER.get(dist, {}).get(bar)
        out.append({"distribution": dist, "policy": BARS[bar][3],
                    "test tasks": int(group["task_index"].nunique()), "seeds": int(group["n"].max()),
                    "return": f"{group['mean'].mean():.1f} ± {group['mean'].std(ddof=0):.1f}",
                    "paper": "-" if paper is None else f"{paper[0]:g} ± {paper[1]:g}"})
    return pd.DataFrame(out)


def plot_single_task(rows: pd.DataFrame, out_dir: str | Path, folder: str | Path | None = None,
                     references: pd.DataFrame | None = None) -> Path:
    """single_task_bcq.png (bars per test task), .md and .csv (the summary) in `out_dir`; the
    references are `references` as given, else the results folder's (computed there if missing)."""
    from mtbrl.pipeline.references import POLICIES, ensure_references

    selected = single_task_rows(rows)
    table = _table(selected)
    if references is None and folder is not None:
        references = ensure_references(folder, selected)
    dists = list(dict.fromkeys(table["distribution"]))
    fig = Figure(figsize=(6.5 * len(dists), 4.2))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(dists), squeeze=False)[0]
    for ax, dist in zip(axes, dists):
        mine = table[table["distribution"] == dist]
        order, ticks = task_order(mine, dist)
        x = np.arange(len(order))
        for k, bar in enumerate(BARS):
            part = mine[mine["bar"] == bar].set_index("task_index").reindex(order)
            ax.bar(x + (k - 0.5) * 0.38, part["mean"], 0.38, yerr=part["std"], capsize=2,
                   label=BARS[bar][3])
        if references is not None and not references.empty:
            refs = references[references["distribution"] == dist]
            for policy, style in REFERENCE_STYLE.items():
                got = refs[refs["policy"] == policy].set_index("task_index").reindex(order)
                if got["return"].notna().any():
                    ax.scatter(x, got["return"], marker="_", s=300, color=style["color"],
                               label=POLICIES[policy], zorder=3)
        ax.set_xticks(x, ticks, rotation=45, fontsize=8)
        ax.set_title(f"{dist}: one teacher without task inference vs SAC per task", fontsize=9)
        ax.set_xlabel("test task")
        ax.set_ylabel("return (mean ± std over seeds)")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{NAME}.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    table_out = summary(table)
    write_atomic_text(out_dir / f"{NAME}.md", to_markdown(table_out) + "\n")
    write_atomic_text(out_dir / f"{NAME}.csv", table_out.to_csv(index=False))
    write_atomic_text(out_dir / f"{NAME}.legend.json", json.dumps(
        {"figure": NAME, "values": list(BARS), "labels": [b[3] for b in BARS.values()],
         "distributions": dists, "summary": table_out.to_dict("records"),
         "per_task": table.to_dict("records")}, indent=1, default=str))
    return path
