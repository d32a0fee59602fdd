"""The Tune side of a sweep: the trainable (one trial = one stage-2 run, or one transfer study)
and the driver-side callback that keeps `metrics.parquet` and `trials.parquet` up to date.

Trials report their new result rows with every `tune.report`, so the tables are built on the
driver from what Tune delivers (no shared file system needed) and rewritten atomically.
"""

from __future__ import annotations

import json
import os
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pyarrow as pa
from ray import tune

from mtbrl.config import ExperimentConfig, load_preset, stable_hash, to_dict
from mtbrl.errors import Interrupted, TrainingError
from mtbrl.pipeline import results

TRIAL_STARTS = "trial_starts.log"


class TuneSession:
    """A stage-2 loop running in-process inside a Tune function trial."""

    rank, world_size = 0, 1

    @contextmanager
    def checkpoint_dir(self):
        ckpt = tune.get_checkpoint()
        if ckpt is None:
            yield None
        else:
            with ckpt.as_directory() as d:
                yield Path(d)

    def report(self, metrics: dict, checkpoint_dir: Path | None, rows: list[dict] | None = None) -> None:
        ckpt = None if checkpoint_dir is None else tune.Checkpoint.from_directory(checkpoint_dir)
        tune.report({**metrics, "rows_json": json.dumps(rows or [], default=str)}, checkpoint=ckpt)


def trial_config(config: dict) -> tuple[ExperimentConfig, dict]:
    """The trial's full config and the overrides that distinguish it."""
    overrides = {**config["point"]["overrides"], **config.get("sampled", {})}
    cfg = load_preset(config["preset"], config["distribution"], seed=config["seed"],
                      data_seed=config["data_seed"])
    cfg = cfg.replace({**config["set"], "stage2.num_workers": config["workers"]})
    cfg = cfg.replace(overrides)
    return cfg, {"distribution": cfg.distribution, "seed": cfg.seed, "data_seed": cfg.data_seed,
                 **overrides}


def trial_name(cfg: ExperimentConfig, params: dict) -> str:
    """Stable across restores: the same trial always resumes the same folder."""
    return f"{cfg.distribution}-{cfg.method}-seed{cfg.seed}-{stable_hash(params)[:10]}"


def trial_fn(config: dict) -> None:
    """One trial: a stage-2 run (or, kind=transfer, a trained policy and its transfer runs)."""
    from mtbrl.pipeline.stages import ensure_stages
    from mtbrl.pipeline.train_job import load_policy, run_stage2, stage2_config, stage2_loop
    from mtbrl.pipeline.transfer_job import run_transfer

    cfg, params = trial_config(config)
    root = Path(config["root"])
    name = trial_name(cfg, params)
    run_dir = root / "runs" / "sweeps" / config["experiment"] / name
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(run_dir / TRIAL_STARTS, "a") as f:  # one line per start: a resumed trial adds one
        f.write(f"{time.time():.3f} pid={os.getpid()}\n")
    stages = ensure_stages(cfg, root, show=False)
    if config["point"]["kind"] == "transfer":
        policy_cfg = cfg.replace({"method": "full"}) if cfg.method != "full" else cfg
        policy_dir = root / "runs" / "sweeps" / config["experiment"] / "policies" / stable_hash(
            to_dict(policy_cfg))
        run_stage2(policy_cfg, root, policy_dir, stages, in_process=True, show=False)
        ident = results.identity(cfg, config["experiment"], name, params,
                                 (stages.stage0_s, stages.stage1_s))
        rows = run_transfer(cfg, load_policy(policy_dir), run_dir / "transfer.parquet", ident,
                            show=False, cpus=0)
        final = max(r["env_steps"] for r in rows)
        tune.report({"env_steps": final, "rows_json": json.dumps(rows, default=str),
                     **{f"return_{m}": _mean(r["return"] for r in rows
                                             if r["method"] == m and r["env_steps"] == final)
                        for m in cfg.transfer.methods}})
        return
    loop_config = stage2_config(cfg, root, run_dir, stages, config["experiment"], name, params)
    if config["in_process"]:
        stage2_loop(loop_config, TuneSession())
        return
    _train_job_in_trial(cfg, root, run_dir, stages, config["experiment"], name, params)


def _train_job_in_trial(cfg, root, run_dir, stages, experiment, name, params) -> None:
    """A TorchTrainer launched from the trial; its rows are forwarded to Tune as they appear."""
    from mtbrl.pipeline.train_job import run_stage2

    error: list[BaseException] = []

    def fit():
        try:
            run_stage2(cfg, root, run_dir, stages, experiment, name, params=params, show=False)
        except BaseException as exc:  # noqa: BLE001 - re-raised in the trial thread below
            error.append(exc)

    thread = threading.Thread(target=fit, daemon=True)
    thread.start()
    table, sent = run_dir / "metrics.parquet", -1
    while True:
        alive = thread.is_alive()
        if table.exists():
            try:
                rows = results.read_results(table).to_pylist()
            except Exception:  # noqa: BLE001 - being replaced: read again next time
                rows = []
            for epoch in sorted({r["epoch"] for r in rows if r["epoch"] > sent}):
                epoch_rows = [r for r in rows if r["epoch"] == epoch]
                tune.report({"epoch": epoch, "loss": epoch_rows[0]["loss"],
                             "mean_return": epoch_rows[0]["mean_return"],
                             "rows_json": json.dumps(epoch_rows, default=str)})
                sent = epoch
        if not alive:
            break
        time.sleep(1.0)
    if error:
        raise error[0]


def _mean(values) -> float | None:
    values = list(values)
    return sum(values) / len(values) if values else None


TRIAL_SCHEMA = pa.schema([
    ("experiment", pa.string()), ("trial_id", pa.string()), ("tune_trial_id", pa.string()),
    ("status", pa.string()), ("kind", pa.string()), ("method", pa.string()),
    ("distribution", pa.string()), ("seed", pa.int64()), ("params", pa.string()),
    ("epochs_done", pa.int64()), ("final_return", pa.float64()), ("best_return", pa.float64()),
    ("wall_s", pa.float64()), ("stage0_s", pa.float64()), ("stage1_s", pa.float64()),
    ("artifact_hashes", pa.string()), ("error", pa.string()), ("updated_at", pa.float64()),
])


class ResultsCallback(tune.Callback):
    """Driver side: upserts every reported row into metrics.parquet and keeps trials.parquet,
    both rewritten atomically on each event (a crash never leaves a half-written table)."""

    def __init__(self, out: str | Path, experiment: str, show: bool = True, total: int | None = None):
        self.out, self.experiment, self.show, self.total = Path(out), experiment, show, total
        self.trials: dict[str, dict] | None = None

    def __setstate__(self, state: dict) -> None:
        """Tune pickles the callback with the experiment and unpickles it on `resume`: fill in the
        settings an older mtbrl did not have, and read the trials table afresh from disk."""
        self.__dict__.update({"show": True, "total": None, **state, "trials": None})

    def on_trial_start(self, iteration, trials, trial, **info):
        self._record(trial, "RUNNING")

    def on_trial_result(self, iteration, trials, trial, result, **info):
        self._record(trial, "RUNNING", result)

    def on_trial_complete(self, iteration, trials, trial, **info):
        row = self._record(trial, "TERMINATED")
        if self.show:
            ret = row.get("final_return")
            done = sum(t["status"] == "TERMINATED" for t in self.trials.values())
            total = self.total or len(trials)  # Tune creates trials lazily
            tail = "" if ret is None else f": final test return {ret:.1f}"
            print(f"  trial {row['trial_id']} finished ({done}/{total}){tail}", flush=True)

    def on_trial_error(self, iteration, trials, trial, **info):
        row = self._record(trial, "ERROR", error=str(getattr(trial, "error_file", "") or "error"))
        if self.show:
            print(f"  trial {row['trial_id']} failed: see {row['error']}", flush=True)

    def _load(self) -> dict[str, dict]:
        if self.trials is None:
            path = self.out / "trials.parquet"
            self.trials = {}
            if path.exists():
                import pyarrow.parquet as pq

                self.trials = {r["trial_id"]: r for r in pq.read_table(path).to_pylist()}
        return self.trials

    def _record(self, trial, status: str, result: dict | None = None, error: str | None = None) -> None:
        trials = self._load()
        cfg, params = trial_config(trial.config)
        name = trial_name(cfg, params)
        row = trials.get(name) or {
            "experiment": self.experiment, "trial_id": name, "kind": trial.config["point"]["kind"],
            "method": cfg.method, "distribution": cfg.distribution, "seed": cfg.seed,
            "params": json.dumps(params, sort_keys=True, default=str), "epochs_done": 0}
        row.update({"tune_trial_id": trial.trial_id, "status": status, "updated_at": time.time()})
        if error is not None:
            row["error"] = error
        rows = json.loads(result.get("rows_json", "[]")) if result else []
        if rows:
            results.upsert(self.out / "metrics.parquet", rows)
            first = rows[0]
            row.update({k: first.get(k) for k in ("stage0_s", "stage1_s", "artifact_hashes")})
            row["wall_s"] = max(r.get("wall_s") or 0.0 for r in rows) or row.get("wall_s")
            if first.get("epoch") is not None:
                row["epochs_done"] = max(row.get("epochs_done") or 0, first["epoch"] + 1)
            evaluated = [r["mean_return"] for r in rows if r.get("mean_return") is not None]
            if rows[0]["kind"] == "transfer":
                last = max(r["env_steps"] for r in rows)
                evaluated = [_mean(r["return"] for r in rows if r["env_steps"] == last)]
            if evaluated:
                row["final_return"] = evaluated[-1]
                row["best_return"] = max([v for v in (row.get("best_return"), *evaluated) if v is not None])
        trials[name] = row
        table = pa.Table.from_pylist([{c: r.get(c) for c in TRIAL_SCHEMA.names} for r in trials.values()],
                                     schema=TRIAL_SCHEMA)
        results.write_table(self.out / "trials.parquet", table)
        return row


def launch(spec, root: Path, storage: str, out: Path, resume: bool = False, show: bool = True):
    """Build (or restore) the Tuner of `spec` and run it to the end."""
    import ray

    from mtbrl.pipeline.sweep import tune_domain

    in_process = spec.runs_in_process
    cpus = 1.0 if in_process else 0.01  # a trial that starts a TorchTrainer holds ~no CPU itself
    trainable = tune.with_resources(trial_fn, {"cpu": cpus})
    path = storage.rstrip("/") + "/" + spec.experiment
    workers = spec.workers_per_trial
    per_trial = 1 if in_process else workers
    limit = spec.max_concurrent_trials or max(1, int(ray.cluster_resources().get("CPU", 1) // per_trial))
    restoring = resume and tune.Tuner.can_restore(path)
    n_trials = spec.n_trials
    # trials checkpoint every epoch, so Tune snapshots its state often; on purpose, not a warning
    os.environ.setdefault("TUNE_WARN_EXCESSIVE_EXPERIMENT_CHECKPOINT_SYNC_THRESHOLD_S", "0")
    if restoring:
        tuner = tune.Tuner.restore(path, trainable, resume_unfinished=True, resume_errored=True)
    else:
        param_space = {
            "distribution": tune.grid_search(spec.distributions), "seed": tune.grid_search(spec.seeds),
            "data_seed": tune.grid_search(spec.data_seeds),
            "point": tune.grid_search(spec.points()),
            "sampled": {k: tune_domain(v) for k, v in spec.sampled().items()},
            "preset": spec.preset, "set": spec.set, "workers": workers,
            "in_process": in_process, "root": str(root), "experiment": spec.experiment}
        tuner = tune.Tuner(
            trainable, param_space=param_space,
            tune_config=tune.TuneConfig(num_samples=spec.num_samples, max_concurrent_trials=limit),
            run_config=tune.RunConfig(name=spec.experiment, storage_path=storage,
                                      callbacks=[ResultsCallback(str(out), spec.experiment, show,
                                                                 n_trials)],
                                      failure_config=tune.FailureConfig(max_failures=1),
                                      checkpoint_config=tune.CheckpointConfig(num_to_keep=2),
                                      verbose=0))
    if show:
        print(f"sweep {spec.experiment}: {n_trials} trials, at most {limit} at a time"
              + (" (resumed)" if restoring else ""), flush=True)
    grid = tuner.fit()
    errors = [r for r in grid if r.error is not None]
    if grid.num_terminated + grid.num_errors < n_trials:  # Tune returns after Ctrl-C, too
        raise Interrupted(f"sweep {spec.experiment}: {grid.num_terminated} of {n_trials} trials "
                          f"finished, {grid.num_errors} failed")
    if show:
        print(f"sweep {spec.experiment}: {len(grid) - len(errors)} trials finished, "
              f"{len(errors)} failed; results in {out}")
    if errors:
        raise TrainingError(f"sweep {spec.experiment}: {len(errors)} of {n_trials} trials failed; "
                            f"`mtbrl status {out}` names each error")
    return grid
