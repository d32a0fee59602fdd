"""`mtbrl quickstart`: HalfCheetahVel (or `--distribution NAME`) end to end on one machine — collect, teachers, the full
model and two comparisons (Contextual BCQ, `neither`), evaluation on the test tasks, Parquet
results, the figures — with a line per stage and a final table: the methods, the full model with
z at the prior mean, the reference policies, and what stages 0-1 reached. Rerunning it resumes."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from mtbrl.errors import ConfigError
from mtbrl.fileio import write_atomic_text
from mtbrl.pipeline.prior_mean import ensure_prior_mean
from mtbrl.pipeline.references import POLICIES, ensure_references, reference_returns

__all__ = ["PRIOR_ROW", "acceptance_line", "distribution_sweep", "final_table", "reference_returns", "run_quickstart",
           "stages_table", "table_references"]


PRIOR_ROW = "full, z at the prior mean"


def final_table(metrics, references: dict[str, list[float]], prior=None) -> str:
    """Markdown: per method (in Table 10's order), the last evaluation's mean test return
    (episodes 3-5) and episode 1; then the full model with z at the prior mean (`prior`: the
    rows of pipeline/prior_mean.py, where given); then one row per reference policy (name -> its
    return on each test task)."""
    rows = metrics[(metrics["kind"] == "stage2") & (metrics["task_index"] >= 0)]
    lines = ["| method | seeds | test return (episodes 3-5) | episode 1 | epochs |",
             "|---|---|---|---|---|"]
    from mtbrl.analysis.aggregate import method_order

    groups = sorted(rows.groupby("method"), key=lambda item: (method_order(item[0]), item[0]))
    for method, group in groups:  # a fixed order, not the order in which trials reported
        last = group[group["epoch"] == group.groupby("trial_id")["epoch"].transform("max")]
        per_seed = last.groupby(_seed_keys(last))["return"].mean()
        first = last["first_episode_return"].mean()
        lines.append(f"| {method} | {len(per_seed)} | {per_seed.mean():.1f} ± {per_seed.std(ddof=0):.1f} "
                     f"| {first:.1f} | {int(last['epoch'].max()) + 1} |")
    if prior is not None and len(prior):
        per_seed = prior.groupby(_seed_keys(prior))["return"].mean()
        lines.append(f"| {PRIOR_ROW} | {len(per_seed)} | {per_seed.mean():.1f} ± "
                     f"{per_seed.std(ddof=0):.1f} | {prior['first_episode_return'].mean():.1f} | - |")
    for name, returns in references.items():
        lines.append(f"| {name} | - | {np.mean(returns):.1f} | - | - |")
    return "\n".join(lines)


def _seed_keys(rows) -> list[str]:
    """What tells one run from another: the stage-2 seed and, where the rows have it, the data
    seed (a sweep over data seeds runs the same stage-2 seed on each)."""
    return [c for c in ("seed", "data_seed") if c in rows.columns]


def stages_table(made: list) -> str:
    """Markdown: what stages 0-1 reached on the training tasks (the `Stages` of each data seed),
    each a mean over the tasks of every data seed: the SAC data's first episode and its final
    policy, and the BCQ teachers on their own tasks."""
    collect = [s for st in made for s in st.collect]
    first = [s["episode_returns"][0] for s in collect if s.get("episode_returns")]
    final = [s["final_return"] for s in collect if s.get("final_return") is not None]
    teachers = [s["bcq_return"] for st in made for s in st.teachers
                if s.get("bcq_return") is not None]
    lines = ["| stages 0-1, training tasks | tasks | mean return |", "|---|---|---|"]
    for name, values in (("SAC data, first episode", first), ("SAC data, final policy", final),
                         ("BCQ teachers, own task", teachers)):
        if values:
            seeds = f" ({len(made)} data seeds)" if len(made) > 1 else ""
            lines.append(f"| {name} | {len(values)}{seeds} | {np.mean(values):.1f} |")
    return "\n".join(lines)


def acceptance_line(metrics) -> str | None:
    """One line: the share of the other tasks' transitions the full model's relabelling accepted
    in each full trial's last logged epoch (the official num_selected_trans_other_tasks, as a
    fraction), mean over trials and range over their tasks, with the reward threshold; None
    without such rows."""
    rows = metrics[(metrics["kind"] == "stage2")
                   & (metrics["method"] == "full")].dropna(subset=["accepted_frac"])
    if rows.empty:
        return None
    last = rows[rows["epoch"] == rows.groupby("trial_id")["epoch"].transform("max")]
    last = last.drop_duplicates("trial_id")
    per_task = [f for t in last["accepted_frac_per_task"] if t is not None for f in t]
    spread = f" (tasks {min(per_task):.0%}-{max(per_task):.0%})" if per_task else ""
    epochs = sorted({int(e) + 1 for e in last["epoch"]})
    return (f"relabelling (full, {len(last)} trial{'s' if len(last) > 1 else ''}, epoch "
            f"{'/'.join(map(str, epochs))}): {last['accepted_frac'].mean():.1%} of the other tasks' "
            f"transitions accepted{spread} at reward threshold "
            f"{last['distill.reward_threshold'].iloc[0]:g}")


def table_references(folder: str | Path, metrics) -> dict[str, list[float]]:
    """Per reference policy (its name in POLICIES), its return on each task of the stage-2
    runs' last evaluations, from the folder's references (computed and stored there when
    missing: the same numbers the figures draw)."""
    rows = metrics[(metrics["kind"] == "stage2") & (metrics["task_index"] >= 0)]
    last = rows[rows["epoch"] == rows.groupby("trial_id")["epoch"].transform("max")]
    refs = ensure_references(folder, last).sort_values("task_index")
    return {POLICIES[p]: refs.loc[refs["policy"] == p, "return"].tolist() for p in POLICIES}


def distribution_sweep(sweep_file: Path, distribution: str | None, root: Path):
    """The sweep file to run and its loaded spec: `sweep_file` itself, or for another
    distribution a copy of it with that distribution and the experiment
    'EXPERIMENT-DISTRIBUTION' (its own results folder), written atomically under
    root/runs/quickstart/ (where `mtbrl resume` finds it again)."""
    import yaml

    from mtbrl.envs import get_distribution
    from mtbrl.pipeline.sweep import load_sweep
    from mtbrl.pipeline.sweep_file import sweep_mapping

    spec = load_sweep(sweep_file)
    if distribution is None or spec.distributions == [distribution]:
        return sweep_file, spec
    get_distribution(distribution)  # an unknown name: one line listing the known ones
    raw = {k: v for k, v in sweep_mapping(sweep_file).items() if k != "distribution"}
    raw.update(experiment=f"{spec.experiment}-{distribution}", distributions=[distribution])
    raw["description"] = f"{raw.get('description', spec.experiment)} (on {distribution})"
    path = root / "runs" / "quickstart" / f"{raw['experiment']}.yaml"
    write_atomic_text(path, f"# made by `mtbrl quickstart --distribution {distribution}` from "
                            f"{sweep_file}\n" + yaml.safe_dump(raw, sort_keys=False))
    return path, load_sweep(path)


def run_quickstart(root: str | Path, sweep_file: str | Path, address: str | None = None,
                   distribution: str | None = None) -> str:
    """The quickstart sweep end to end with a line per stage and the final table; `distribution`
    runs the same sweep on another distribution (results/EXPERIMENT-DISTRIBUTION)."""
    from mtbrl.pipeline.stages import ensure_stages
    from mtbrl.pipeline.sweep import check_recorded, run_sweep, stage01_configs
    from mtbrl.pipeline.runtime import ensure_ray

    sweep_file = Path(sweep_file)
    if not sweep_file.exists():
        raise ConfigError(f"{sweep_file}: quickstart sweep file not found; run from the repository "
                          "root or pass --sweep")
    root = Path(root).absolute()
    sweep_file, spec = distribution_sweep(sweep_file, distribution, root)
    trials = spec.trials()
    check_recorded(spec, root, trials, resume=True)  # an edited sweep is refused before stages 0-1
    start = time.time()
    ensure_ray(address)
    # the stage 0-1 configs the sweep's trials need (one per data seed), as run_sweep makes them
    cfgs = list(stage01_configs(trials).values())
    cfg = cfgs[0]
    seeds = "" if spec.data_seeds == [0] else f", data seeds {', '.join(map(str, spec.data_seeds))}"
    print(f"[1/4] stages 0-1: SAC data collection and BCQ teachers for {cfg.distribution} "
          f"({cfg.collect.interactions} transitions per task{seeds})", flush=True)
    stages = [ensure_stages(c, root, evaluate=True) for c in cfgs]
    rets = [s["bcq_return"] for st in stages for s in st.teachers]
    print(f"      teachers' own-task returns: mean {np.mean(rets):.1f} "
          f"(min {min(rets):.1f}, max {max(rets):.1f}) after {time.time() - start:.0f} s", flush=True)
    print(f"[2/4] stage 2: {', '.join(p['overrides'].get('method', cfg.method) for p in spec.points())} "
          "as a Ray Tune sweep", flush=True)
    out = run_sweep(sweep_file, root, resume=True, address=address)
    print(f"[3/4] figures after {time.time() - start:.0f} s", flush=True)
    from mtbrl.analysis import load_results, make_figures

    made = make_figures(out, out / "figures")  # stores the reference returns in `out` first
    for name, path in made.items():
        print(f"      {name}: {path}")
    print(f"[4/4] test returns on {cfg.distribution}'s test tasks", flush=True)
    metrics = load_results(out)
    prior = ensure_prior_mean(root, out, metrics)  # the full model's trials, z at the prior mean
    table = final_table(metrics, table_references(out, metrics), prior) + "\n\n" + stages_table(stages)
    accepted = acceptance_line(metrics)
    if accepted:
        table += "\n\n" + accepted
    write_atomic_text(out / "final_table.md", table + "\n")
    print(table)
    print(f"quickstart finished in {(time.time() - start) / 60:.1f} min; results in {out}")
    return table
