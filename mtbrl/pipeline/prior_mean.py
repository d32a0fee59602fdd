"""The full model with task inference switched off: each finished full-model trial's last policy
evaluated again with z held at the prior mean (`algos.evaluate.PriorMeanPolicy`), on the same tasks,
protocol and episode seeds as its own last evaluation, so the two differ only in z.

It is the reference that says whether the students use what the encoder infers (a full model no
better than its z-at-prior self learnt one policy for all tasks). A results folder keeps the
returns in `prior_mean.parquet` (one row per trial and task; written atomically, merged with what
is there): a rerun of the quickstart evaluates only the trials that are not in it yet."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from mtbrl.fileio import atomic_path, read_parquet

FILE = "prior_mean.parquet"
SCHEMA = pa.schema([("trial_id", pa.string()), ("method", pa.string()), ("seed", pa.int64()),
                    ("data_seed", pa.int64()), ("task_index", pa.int64()),
                    ("return", pa.float64()), ("first_episode_return", pa.float64())])


def read_prior_mean(folder: str | Path) -> pd.DataFrame:
    path = Path(folder) / FILE
    if not path.exists():
        return SCHEMA.empty_table().to_pandas()
    return read_parquet(path, "prior-mean returns").select(SCHEMA.names).cast(SCHEMA).to_pandas()


def trial_dir(root: str | Path, experiment: str, trial_id: str) -> Path:
    """Where a sweep trial's run folder is (pipeline/tune_job.py's trial_fn makes it)."""
    return Path(root) / "runs" / "sweeps" / experiment / trial_id


def evaluate_last(run_dir: str | Path, prior_mean: bool = True) -> list:
    """The run's final policy (with z at the prior mean, or as it is) under its last
    evaluation's protocol and seed: one `TaskEvaluation` per evaluation task. As it is, the
    returns are the run's own last evaluation's."""
    from mtbrl.algos.evaluate import PriorMeanPolicy
    from mtbrl.config import load_yaml
    from mtbrl.pipeline.eval_queue import evaluation_seed
    from mtbrl.pipeline.stage2 import evaluate_policy
    from mtbrl.pipeline.train_job import load_policy

    cfg = load_yaml(Path(run_dir) / "config.yaml")
    last = cfg.stage2.epochs - 1
    policy = load_policy(run_dir)
    return evaluate_policy(PriorMeanPolicy(policy) if prior_mean else policy, cfg,
                           seed=evaluation_seed(cfg, last))


def ensure_prior_mean(root: str | Path, folder: str | Path, metrics: pd.DataFrame,
                      method: str = "full") -> pd.DataFrame:
    """The folder's prior-mean returns, first evaluating every finished `method` trial of its
    stage-2 results that has none yet (finished: its last epoch is the run's last, and its
    policy file is there)."""
    from mtbrl.pipeline.train_job import POLICY_FILE

    have = read_prior_mean(folder)
    rows = metrics[(metrics["kind"] == "stage2") & (metrics["method"] == method)
                   & (metrics["task_index"] >= 0)]
    new = []
    for trial_id, group in rows.groupby("trial_id"):
        run_dir = trial_dir(root, group["experiment"].iloc[0], trial_id)
        if trial_id in set(have["trial_id"]) or not (run_dir / POLICY_FILE).is_file():
            continue
        evals = evaluate_last(run_dir)
        seed, data_seed = int(group["seed"].iloc[0]), int(group["data_seed"].iloc[0])
        new += [{"trial_id": trial_id, "method": method, "seed": seed, "data_seed": data_seed,
                 "task_index": i, "return": e.reported_return,
                 "first_episode_return": e.episode_returns[0]} for i, e in enumerate(evals)]
    if not new:
        return have
    table = pd.concat([have, pd.DataFrame(new)], ignore_index=True)
    path = Path(folder) / FILE
    with atomic_path(path) as tmp:
        pq.write_table(pa.Table.from_pandas(table, schema=SCHEMA, preserve_index=False), tmp)
    return read_prior_mean(folder)
