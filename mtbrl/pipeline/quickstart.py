"""`mtbrl quickstart`: HalfCheetahVel end to end on one machine — collect, teachers, the full
model and two comparisons (Contextual BCQ, `neither`), evaluation on the test tasks, Parquet
results, the figures — with a line per stage and a final table. Rerunning it resumes."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from mtbrl.errors import ConfigError
from mtbrl.fileio import write_atomic_text


def reference_returns(distribution: str, tasks: list, policy: str = "random", episodes: int = 1,
                      seed: int = 0, env_options: dict | None = None) -> list[float]:
    """What every table needs beside the learners, per evaluation task: uniform random actions
    (`random`) or standing still (`zero`: the zero action, what a policy that learnt nothing does)."""
    from mtbrl.algos.online import rollout
    from mtbrl.envs import make_env

    if policy not in ("random", "zero"):
        raise ValueError(f"reference policy must be 'random' or 'zero', got {policy!r}")
    out = []
    for i, task in enumerate(tasks):
        env = make_env(distribution, task=task, **(env_options or {}))
        env.action_space.seed(seed + i)
        act = ((lambda o, e=env: e.action_space.sample()) if policy == "random"
               else (lambda o, e=env: np.zeros(e.action_space.shape, e.action_space.dtype)))
        out.append(float(np.mean(rollout(env, act, episodes, seed=seed + i))))
    return out


def final_table(metrics, references: dict[str, list[float]]) -> str:
    """Markdown: per method (in Table 10's order), the last evaluation's mean test return
    (episodes 3-5) and episode 1; then one row per reference policy (name -> its return on each
    test task)."""
    rows = metrics[(metrics["kind"] == "stage2") & (metrics["task_index"] >= 0)]
    lines = ["| method | seeds | test return (episodes 3-5) | episode 1 | epochs |",
             "|---|---|---|---|---|"]
    from mtbrl.analysis.aggregate import method_order

    groups = sorted(rows.groupby("method"), key=lambda item: (method_order(item[0]), item[0]))
    for method, group in groups:  # a fixed order, not the order in which trials reported
        last = group[group["epoch"] == group.groupby("trial_id")["epoch"].transform("max")]
        per_seed = last.groupby("seed")["return"].mean()
        first = last["first_episode_return"].mean()
        lines.append(f"| {method} | {len(per_seed)} | {per_seed.mean():.1f} ± {per_seed.std(ddof=0):.1f} "
                     f"| {first:.1f} | {int(last['epoch'].max()) + 1} |")
    for name, returns in references.items():
        lines.append(f"| {name} | - | {np.mean(returns):.1f} | - | - |")
    return "\n".join(lines)


def run_quickstart(root: str | Path, sweep_file: str | Path, address: str | None = None) -> str:
    import pandas as pd

    from mtbrl.config import load_preset, to_dict
    from mtbrl.pipeline.stages import ensure_stages
    from mtbrl.pipeline.sweep import load_sweep, run_sweep
    from mtbrl.pipeline.runtime import ensure_ray
    from mtbrl.pipeline.stage2 import evaluation_tasks

    sweep_file = Path(sweep_file)
    if not sweep_file.exists():
        raise ConfigError(f"{sweep_file}: quickstart sweep file not found; run from the repository "
                          "root or pass --sweep")
    spec = load_sweep(sweep_file)
    root = Path(root).absolute()
    start = time.time()
    ensure_ray(address)
    cfg = load_preset(spec.preset, spec.distributions[0])
    print(f"[1/4] stages 0-1: SAC data collection and BCQ teachers for {cfg.distribution} "
          f"({cfg.collect.interactions} transitions per task)", flush=True)
    stages = ensure_stages(cfg, root, evaluate=True)
    rets = [s["bcq_return"] for s in stages.teachers]
    print(f"      teachers' own-task returns: mean {np.mean(rets):.1f} "
          f"(min {min(rets):.1f}, max {max(rets):.1f}) after {time.time() - start:.0f} s", flush=True)
    print(f"[2/4] stage 2: {', '.join(p['overrides'].get('method', cfg.method) for p in spec.points())} "
          "as a Ray Tune sweep", flush=True)
    out = run_sweep(sweep_file, root, resume=True, address=address)
    print(f"[3/4] figures after {time.time() - start:.0f} s", flush=True)
    from mtbrl.analysis import make_figures

    made = make_figures(out, out / "figures")
    for name, path in made.items():
        print(f"      {name}: {path}")
    print(f"[4/4] test returns on {cfg.distribution}'s test tasks", flush=True)
    metrics = pd.read_parquet(out / "metrics.parquet")
    tasks = evaluation_tasks(cfg)
    table = final_table(metrics, {
        "random policy": reference_returns(cfg.distribution, tasks, "random", env_options=to_dict(cfg.env)),
        "zero action (standing still)": reference_returns(cfg.distribution, tasks, "zero",
                                                          env_options=to_dict(cfg.env))})
    write_atomic_text(out / "final_table.md", table + "\n")
    print(table)
    print(f"quickstart finished in {(time.time() - start) / 60:.1f} min; results in {out}")
    return table
