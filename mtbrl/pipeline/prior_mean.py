"""The full model with task inference switched off: each finished full-model trial's last policy
evaluated again with z held at the prior mean (`algos.evaluate.PriorMeanPolicy`), on the same tasks,
protocol and episode seeds as its own last evaluation, so the two differ only in z.

It is the reference that says whether the students use what the encoder infers (a full model no
better than its z-at-prior self learnt one policy for all tasks). A results folder keeps the
returns in `prior_mean.parquet` (one row per trial and task; written atomically, merged with what
is there, keyed by trial and config): a rerun of the quickstart evaluates only the trials that
are not in it yet, and a trial retrained under another config again."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from mtbrl.fileio import atomic_path, read_folder_table
from mtbrl.pipeline.trials import trial_dir

FILE = "prior_mean.parquet"
SCHEMA = pa.schema([("trial_id", pa.string()), ("config_hash", pa.string()), ("method", pa.string()),
                    ("seed", pa.int64()), ("data_seed", pa.int64()), ("task_index", pa.int64()),
                    ("return", pa.float64()), ("first_episode_return", pa.float64())])


def read_prior_mean(folder: str | Path) -> pd.DataFrame:
    return read_folder_table(Path(folder) / FILE, SCHEMA, "prior-mean returns")


def finished_run(run_dir: Path):
    """The config of the run in `run_dir` if its policy file is there and newer than its config
    (a run restarted under another config has not exported its policy yet), else None."""
    from mtbrl.config import load_yaml
    from mtbrl.pipeline.train_job import POLICY_FILE

    policy, config = run_dir / POLICY_FILE, run_dir / "config.yaml"
    if not (policy.is_file() and config.is_file()) or policy.stat().st_mtime < config.stat().st_mtime:
        return None
    return load_yaml(config)


def evaluate_last(run_dir: str | Path, last_epoch: int, prior_mean: bool = True,
                  cfg=None) -> list:
    """The run's final policy (with z at the prior mean, or as it is) under the protocol and
    seed of its evaluation after epoch `last_epoch` (its last): one `TaskEvaluation` per
    evaluation task. As it is, the returns are the run's own last evaluation's. `cfg`: the
    run's config when the caller has read it already (`finished_run`)."""
    from mtbrl.algos.evaluate import PriorMeanPolicy
    from mtbrl.config import load_yaml
    from mtbrl.pipeline.eval_queue import evaluation_seed
    from mtbrl.pipeline.stage2 import evaluate_policy
    from mtbrl.pipeline.train_job import load_policy

    if cfg is None:
        cfg = load_yaml(Path(run_dir) / "config.yaml")
    policy = load_policy(run_dir)
    return evaluate_policy(PriorMeanPolicy(policy) if prior_mean else policy, cfg,
                           seed=evaluation_seed(cfg, last_epoch))


def ensure_prior_mean(root: str | Path, folder: str | Path, metrics: pd.DataFrame,
                      method: str = "full") -> pd.DataFrame:
    """The prior-mean returns of the `method` trials of `metrics` (a results folder's stage-2
    rows), first evaluating each finished one (`finished_run`) whose returns the folder does not
    hold for its present config."""
    from mtbrl.pipeline.results import STAGE2_SECTIONS

    have = read_prior_mean(folder)
    rows = metrics[(metrics["kind"] == "stage2") & (metrics["method"] == method)
                   & (metrics["task_index"] >= 0)]
    kept, new = [], []
    for trial_id, group in rows.groupby("trial_id"):
        run_dir = trial_dir(root, group["experiment"].iloc[0], trial_id)
        cfg = finished_run(run_dir)
        if cfg is None:
            continue
        key = cfg.section_hash(*STAGE2_SECTIONS)
        known = have[(have["trial_id"] == trial_id) & (have["config_hash"] == key)]
        if len(known):
            kept.append(known)
            continue
        evals = evaluate_last(run_dir, int(group["epoch"].max()), cfg=cfg)
        seed, data_seed = int(group["seed"].iloc[0]), int(group["data_seed"].iloc[0])
        new += [{"trial_id": trial_id, "config_hash": key, "method": method, "seed": seed,
                 "data_seed": data_seed, "task_index": i, "return": e.reported_return,
                 "first_episode_return": e.episode_returns[0]} for i, e in enumerate(evals)]
    current = pd.concat(kept, ignore_index=True) if kept else have.iloc[:0]
    if not new:
        return current
    current = pd.concat([current, pd.DataFrame(new)], ignore_index=True)
    others = have[~have["trial_id"].isin(set(rows["trial_id"]))]  # other methods' or runs' trials
    path = Path(folder) / FILE
    with atomic_path(path) as tmp:
        pq.write_table(pa.Table.from_pandas(pd.concat([others, current], ignore_index=True),
                                            schema=SCHEMA, preserve_index=False), tmp)
    return current
