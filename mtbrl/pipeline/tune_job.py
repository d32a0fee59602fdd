"""The Tune side of a sweep: the trainable (one trial = one stage-2 run, or one transfer study),
its reservation, and the driver-side callback that keeps `trials.parquet`.

A trial writes its result rows itself, as Parquet parts of the sweep's results table
(mtbrl.data.results); Tune carries only a few scalars per report (epoch, loss, mean test
return), so nothing grows in Tune's own logs and the driver's work per report is constant. When
a trial finishes, the driver compacts its parts into one and records its final numbers.
A trial with several Train workers runs a TorchTrainer whose reports reach Tune through Ray's
own bridge (ray.tune.integration.ray_train.TuneReportCallback).
"""

from __future__ import annotations

import json
import os
import time
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import pyarrow as pa
from ray import tune

from mtbrl.data.results import smoothed_last
from mtbrl.errors import Interrupted
from mtbrl.pipeline import results
from mtbrl.pipeline.status import read_trials
from mtbrl.pipeline.trials import TRIAL_KEY, Plan, Trial, trial_dir

TRIAL_STARTS = "trial_starts.log"
WRITE_EVERY_S = 5.0  # trials.parquet after a result: at most this often (at once on a state change)


class TuneSession:
    """A stage-2 loop running in-process inside a Tune function trial."""

    rank, world_size = 0, 1

    def device(self, spec: str):
        """The GPU Ray gave this trial (stage2.gpus_per_worker), else the CPU."""
        from mtbrl.pipeline.runtime import task_device

        return task_device(spec)

    @contextmanager
    def checkpoint_dir(self):
        ckpt = tune.get_checkpoint()
        if ckpt is None:
            yield None
        else:
            with ckpt.as_directory() as d:
                yield Path(d)

    def report(self, metrics: dict, checkpoint_dir: Path | None) -> None:
        ckpt = None if checkpoint_dir is None else tune.Checkpoint.from_directory(checkpoint_dir)
        tune.report(metrics, checkpoint=ckpt)  # the rows are in the results table already


def tune_domain(value):
    """A sweep file's sampled entry as Tune's search space."""
    (name, values), = value.items()
    if name == "choice":
        return tune.choice(values)
    return (tune.uniform if name == "uniform" else tune.loguniform)(*values)


def param_space(plan: Plan, sampled: dict) -> dict:
    """One grid over the trials' names, and one entry per swept value: Tune's tables get a
    column per dotted key, and every trial is the one `plan` resolved."""
    values = {name: t.params for name, t in plan.trials.items()}
    keys = sorted({k for t in plan.trials.values() for k in t.params})
    space = {TRIAL_KEY: tune.grid_search(list(plan.trials))}
    for key in keys:
        space[key] = tune.sample_from(lambda config, k=key: values[config[TRIAL_KEY]].get(k))
    space.update({k: tune_domain(v) for k, v in sampled.items()})
    return space


def reservation(plan: Plan, cpus: int = 1) -> tune.PlacementGroupFactory:
    """The trial's bundle (`cpus` CPUs, its stage2.cpus_per_worker, and `plan.gpus` GPUs
    in-process; none when it only drives a TorchTrainer, whose workers Train reserves) and
    `plan.children` 1-CPU bundles for its child tasks (evaluation, transfer runs): Tune places
    every child task of the trial in them. With none (an in-process trial that evaluates itself)
    the trial holds its own bundle only."""
    head = ({"CPU": float(cpus), **({"GPU": plan.gpus} if plan.gpus else {})}
            if plan.in_process else {})
    return tune.PlacementGroupFactory([head] + [{"CPU": 1.0}] * plan.children)


CPUS_KEY = "stage2.cpus_per_worker"


class TrialResources:
    """Tune's request for each trial (`tune.with_resources` takes a function of the trial's
    config): an in-process trial holds its own `stage2.cpus_per_worker` CPUs, and its stage-2
    loop sets torch's threads to what Ray assigned, so one sweep can give one method more cores
    than another (the quickstart's Contextual BCQ). Keeps only what the request needs, not the
    trials' configs."""

    def __init__(self, plan: Plan):
        self.cpus = {name: t.cfg.stage2.cpus_per_worker for name, t in plan.trials.items()}
        self.shape = replace(plan, trials={}, stage_times={})  # what `reservation` reads

    def cpus_of(self, config: dict) -> int:
        return config.get(CPUS_KEY) or self.cpus[config[TRIAL_KEY]]  # a value Tune drew first

    def __call__(self, config: dict) -> tune.PlacementGroupFactory:
        return reservation(self.shape, self.cpus_of(config))

    def held(self, workers: int = 0) -> list[float]:
        """The distinct CPU counts the trials hold, with their Train `workers`' (not in-process:
        `workers` x its stage2.cpus_per_worker), smallest first."""
        return sorted({sum(b.get("CPU", 0) for b in reservation(self.shape, c).bundles)
                       + workers * c for c in self.cpus.values()} or {1.0})


def trial_fn(config: dict, plan: Plan) -> None:
    """One trial: a stage-2 run (or, kind=transfer, a trained policy and its transfer runs)."""
    from mtbrl.pipeline.runtime import assigned_cpus
    from mtbrl.pipeline.stages import ensure_stages
    from mtbrl.pipeline.train_job import run_stage2, stage2_config, stage2_loop

    trial = plan.trial(config)  # resolved once on the driver; Tune's draws applied here
    root = Path(plan.root)
    run_dir = trial_dir(root, plan.experiment, trial.name)
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(run_dir / TRIAL_STARTS, "a") as f:  # one line per start: a resumed trial adds one
        f.write(f"{time.time():.3f} pid={os.getpid()} cpus={assigned_cpus()}\n")
    # the driver made stages 0-1 before Tune started; a trial without child bundles holds every
    # CPU their Ray tasks could use, so it only finds them (an error, not a wait for ever)
    stages = ensure_stages(trial.cfg, root, show=False,
                           make=bool(plan.children) or not plan.in_process)
    if trial.kind == "transfer":
        _transfer_trial(trial, plan, stages)
        return
    common = dict(table=plan.table, settings=plan.settings)
    if plan.in_process:  # without child bundles (children_per_trial 0) it evaluates itself
        children = None if plan.children else {"cpus": None}
        stage2_loop(stage2_config(trial.cfg, root, run_dir, stages, plan.experiment, trial.name,
                                  trial.params, children=children, **common), TuneSession())
        return
    import ray
    from ray.tune.integration.ray_train import TuneReportCallback

    children = {"cpus": 1, "placement_group": ray.util.get_current_placement_group()}
    run_stage2(trial.cfg, root, run_dir, stages, plan.experiment, trial.name, params=trial.params,
               show=False, callbacks=(TuneReportCallback(),), children=children, **common)


def _transfer_trial(trial: Trial, plan: Plan, stages) -> None:
    """The full model of the trial's stage-2 settings (trained once for every trial that shares
    them), then every transfer method on every test task; curves are cached by what they read.
    Without `mbml_init` among transfer.methods nothing reads a policy and none is trained (appendix
    G's SAC per test task)."""
    from mtbrl.pipeline.train_job import POLICY_FILE, load_policy, run_stage2
    from mtbrl.pipeline.transfer_job import final_returns, locked, run_transfer

    cfg, root = trial.cfg, Path(plan.root)
    key = policy = None
    hashes = {"data": stages.data_dir.name}
    if "mbml_init" in cfg.transfer.methods:
        policy_cfg = cfg if cfg.method == "full" else cfg.replace({"method": "full"})
        key = policy_cfg.section_hash(*results.STAGE2_SECTIONS)
        policy_dir = root / "runs" / "policies" / f"{cfg.distribution}-full-seed{cfg.seed}-{key}"
        with locked(policy_dir / ".lock"):
            if not (policy_dir / POLICY_FILE).exists():
                source = finished_policy(root, key)
                if source is not None:  # a stage-2 trial already trained this very policy
                    copy_policy(source, policy_dir)
                else:
                    run_stage2(policy_cfg, root, policy_dir, stages, in_process=True, show=False)
        policy, hashes["policy"] = load_policy(policy_dir), key
    ident = results.identity(cfg, plan.experiment, trial.name, trial.params,
                             (stages.stage0_s, stages.stage1_s), hashes, plan.settings)
    writer = results.ResultsWriter(plan.table, trial.name, results.results_schema(plan.settings),
                                   flush_units=1).start()

    def report(rows, done, total):
        tune.report({"curves_done": done, "curves": total,
                     **{f"return_{m}": v for m, v in final_returns(rows).items()}})

    run_transfer(cfg, policy, writer, ident, show=False, store=root,
                 policy_key=key, on_curve=report, gpus=0)  # the bundles hold no GPU for them


def finished_policy(root: Path, key: str) -> Path | None:
    """A finished stage-2 run in the workspace (a sweep trial's folder, runs/sweeps/EXP/TRIAL, or
    one of runs/DISTRIBUTION/RUN and runs/policies/NAME) whose exported policy was trained with
    stage-2 settings hashing to `key`: the policy a transfer trial of those settings would train
    (the same seeds; the code version is not compared), so it is reused rather than trained
    again. A policy older than its folder's config.yaml is an earlier run's, left while the folder
    trains again (config.yaml is written at the start, the policy at the end): passed over, as
    are folders whose config does not load (another version's)."""
    from mtbrl.config import load_yaml
    from mtbrl.errors import MtbrlError
    from mtbrl.pipeline.train_job import POLICY_FILE

    runs = Path(root) / "runs"
    for policy in sorted([*runs.glob(f"sweeps/*/*/{POLICY_FILE}"), *runs.glob(f"*/*/{POLICY_FILE}")]):
        config = policy.parent / "config.yaml"
        if not config.is_file() or policy.stat().st_mtime < config.stat().st_mtime:
            continue
        try:
            cfg = load_yaml(config)
        except MtbrlError:
            continue
        if cfg.section_hash(*results.STAGE2_SECTIONS) == key:
            return policy.parent
    return None


def copy_policy(source: Path, policy_dir: Path) -> None:
    """The policy and config of the finished run `source` into `policy_dir` (each atomically),
    with `source.txt` naming where they came from."""
    import shutil

    from mtbrl.fileio import atomic_path, write_atomic_text
    from mtbrl.pipeline.train_job import POLICY_FILE

    policy_dir.mkdir(parents=True, exist_ok=True)
    for name in ("config.yaml", POLICY_FILE):  # the policy last: its presence means finished
        with atomic_path(policy_dir / name) as tmp:
            shutil.copyfile(source / name, tmp)
    write_atomic_text(policy_dir / "source.txt", f"{source}\n")


TRIAL_SCHEMA = pa.schema([
    ("experiment", pa.string()), ("trial_id", pa.string()), ("tune_trial_id", pa.string()),
    ("status", pa.string()), ("kind", pa.string()), ("method", pa.string()),
    ("distribution", pa.string()), ("seed", pa.int64()), ("params", pa.string()),
    ("epochs_done", pa.int64()), ("final_return", pa.float64()), ("smoothed_return", pa.float64()),
    ("final_returns", pa.string()),
    ("wall_s", pa.float64()), ("stage0_s", pa.float64()), ("stage1_s", pa.float64()),
    ("artifact_hashes", pa.string()), ("error", pa.string()), ("updated_at", pa.float64()),
])


def error_line(error) -> str:
    """The line that says what went wrong: the root cause's message, not Ray's traceback."""
    while getattr(error, "cause", None) is not None and error.cause is not error:
        error = error.cause
    text = str(error).strip()
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if isinstance(error, Exception) and type(error).__module__.startswith("mtbrl"):
        return f"{type(error).__name__}: {lines[0] if lines else ''}"
    return lines[-1] if lines else type(error).__name__


class ResultsCallback(tune.Callback):
    """Driver side: one row per trial in trials.parquet (rewritten atomically on a state change,
    and at most every WRITE_EVERY_S on results); a finished trial's parts are compacted."""

    def __init__(self, out: str | Path, plan: Plan, show: bool = True):
        self.out, self.plan, self.show = Path(out), plan, show
        self.trials: dict[str, dict] | None = None
        self.written = 0.0

    def __getstate__(self) -> dict:
        return {**self.__dict__, "trials": None}  # reread from disk on restore

    def on_trial_start(self, iteration, trials, trial, **info):
        self._record(trial, "RUNNING")

    def on_trial_result(self, iteration, trials, trial, result, **info):
        self._record(trial, "RUNNING", result)

    def on_trial_complete(self, iteration, trials, trial, **info):
        row = self._record(trial, "TERMINATED", final=True)
        if self.show:
            done = sum(t["status"] == "TERMINATED" for t in self.trials.values())
            ret = row.get("final_return")
            tail = "" if ret is None else f": final test return {ret:.1f}"
            if row.get("final_returns"):
                tail = ": " + ", ".join(f"{m} {v:.1f}" for m, v in json.loads(row["final_returns"]).items())
            print(f"  trial {row['trial_id']} finished ({done}/{len(self.plan.trials)}){tail}", flush=True)

    def on_trial_error(self, iteration, trials, trial, **info):
        error = trial.get_error() if hasattr(trial, "get_error") else None
        row = self._record(trial, "ERROR", error=error_line(error) if error else "error")
        if self.show:
            print(f"  trial {row['trial_id']} failed: {row['error']}", flush=True)

    def _load(self) -> dict[str, dict]:
        if self.trials is None:
            path = self.out / "trials.parquet"
            self.trials = {}
            if path.exists():
                import pyarrow.parquet as pq

                self.trials = {r["trial_id"]: r for r in pq.read_table(path).to_pylist()}
        return self.trials

    def _record(self, trial, status: str, result: dict | None = None, error: str | None = None,
                final: bool = False) -> dict:
        trials = self._load()
        base, name, params = self.plan.name(trial.config)
        stage0, stage1, hashes = self.plan.stage_times.get(base.name, (None, None, None))
        row = trials.get(name) or {
            "experiment": self.plan.experiment, "trial_id": name, "kind": base.kind,
            "method": params.get("method", base.cfg.method), "distribution": base.cfg.distribution,
            "seed": base.cfg.seed, "params": json.dumps(params, sort_keys=True, default=str),
            "stage0_s": stage0, "stage1_s": stage1, "artifact_hashes": hashes}
        changed = row.get("status") != status
        row.update({"tune_trial_id": trial.trial_id, "status": status, "updated_at": time.time()})
        if error is not None:
            row["error"] = error
        if result:
            if result.get("epoch") is not None:
                row["epochs_done"] = int(result["epoch"]) + 1
            if result.get("mean_return") is not None:
                row["final_return"] = float(result["mean_return"])
            if result.get("wall_s") is not None:
                row["wall_s"] = float(result["wall_s"])
            returns = {k[len("return_"):]: v for k, v in result.items() if k.startswith("return_")}
            if returns:
                row["final_returns"] = json.dumps(returns, sort_keys=True)
        if final:
            row.update(self._finish(name))
        trials[name] = row
        if changed or final or time.time() - self.written >= WRITE_EVERY_S:
            self._write()
        return row

    def _finish(self, name: str) -> dict:
        """Compact the trial's parts; its final numbers from its own rows."""
        table = results.compact(self.plan.table, name)
        if table is None:
            return {}
        rows = [r for r in table.select(["kind", "method", "epoch", "env_steps", "task_index",
                                         "return", "mean_return", "wall_s"]).to_pylist()]
        walls = [r["wall_s"] for r in rows if r["wall_s"] is not None]
        out = {"wall_s": max(walls)} if walls else {}
        if rows[0]["kind"] == "transfer":
            from mtbrl.pipeline.transfer_job import final_returns

            return {**out, "final_returns": json.dumps(final_returns(rows), sort_keys=True)}
        by_epoch = {r["epoch"]: r["mean_return"] for r in rows if r["task_index"] >= 0}
        series = [by_epoch[e] for e in sorted(by_epoch)]
        out["epochs_done"] = max(r["epoch"] for r in rows) + 1
        if series:
            out.update(final_return=series[-1], smoothed_return=smoothed_last(series))
        return out

    def _write(self) -> None:
        table = pa.Table.from_pylist([{c: r.get(c) for c in TRIAL_SCHEMA.names}
                                      for r in self.trials.values()], schema=TRIAL_SCHEMA)
        results.write_table(self.out / "trials.parquet", table)
        self.written = time.time()


def launch(spec, plan: Plan, storage: str, out: Path, resume: bool = False,
           show: bool = True) -> list[tuple[str, str | None]]:
    """Build (or restore) the Tuner of the sweep and run it to the end; returns every trial's
    name and its error line (None: finished)."""
    import ray

    resources = TrialResources(plan)
    trainable = tune.with_resources(tune.with_parameters(trial_fn, plan=plan), resources)
    path = storage.rstrip("/") + "/" + plan.experiment
    held = resources.held(0 if plan.in_process else plan.workers)
    cpus = ray.cluster_resources().get("CPU", 1)
    limit = spec.max_concurrent_trials or max(1, int(cpus // held[0]))
    restoring = resume and tune.Tuner.can_restore(path)
    n_trials = len(plan.trials)
    # trials checkpoint every epoch, so Tune snapshots its state often; on purpose, not a warning
    os.environ.setdefault("TUNE_WARN_EXCESSIVE_EXPERIMENT_CHECKPOINT_SYNC_THRESHOLD_S", "0")
    if restoring:
        tuner = tune.Tuner.restore(path, trainable, resume_unfinished=True, resume_errored=True)
    else:
        tuner = tune.Tuner(
            trainable, param_space=param_space(plan, spec.sampled()),
            tune_config=tune.TuneConfig(num_samples=1, max_concurrent_trials=limit),
            run_config=tune.RunConfig(name=plan.experiment, storage_path=storage,
                                      callbacks=[ResultsCallback(str(out), plan, show)],
                                      failure_config=tune.FailureConfig(max_failures=1),
                                      checkpoint_config=tune.CheckpointConfig(num_to_keep=2),
                                      verbose=0))
    if show:
        held = (f"{held[0]:g} CPU" + ("" if held[0] == 1 else "s") if len(held) == 1
                else f"{held[0]:g} to {held[-1]:g} CPUs")
        # a restored Tuner keeps the TuneConfig (max_concurrent_trials) it was started with
        at_once = "as many at a time as when it started" if restoring else f"at most {limit} at a time"
        print(f"sweep {plan.experiment}: {len(plan.trials)} trials, {at_once}, each holding "
              f"{held}" + (" (resumed)" if restoring else ""), flush=True)
    grid = tuner.fit()
    outcome = [(plan.name(r.config)[1], None if r.error is None else error_line(r.error))
               for r in grid]
    failed = sum(e is not None for _, e in outcome)
    # Tune returns after Ctrl-C too, and counts the trials it stopped then as terminated: the
    # finished ones are those the results callback saw complete (trials.parquet)
    done = sum(t["status"] == "TERMINATED" for t in read_trials(out)) \
        if (Path(out) / "trials.parquet").exists() else 0
    if done + failed < n_trials:
        raise Interrupted(f"sweep {plan.experiment}: {done} of {n_trials} trials finished, "
                          f"{failed} failed")
    if show:
        print(f"sweep {plan.experiment}: {len(outcome) - failed} trials finished, {failed} failed; "
              f"results in {out}", flush=True)
    return outcome
