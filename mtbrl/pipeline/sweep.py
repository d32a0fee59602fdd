"""Sweep files (tune_configs/*.yaml): parsing and validation before anything runs, every trial
resolved once (`SweepSpec.trials`), and the driver that ensures stages 0-1 once, runs every trial
through a Ray Tune `Tuner` (pipeline/tune_job.py) and fails naming the trials that failed."""

from __future__ import annotations

import itertools
import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from mtbrl.config import PRESETS, ExperimentConfig, key_dict, load_preset, stable_hash
from mtbrl.data.results import setting_value
from mtbrl.fileio import exclusive_lock
from mtbrl.errors import ConfigError, MtbrlError, TrainingError
from mtbrl.pipeline.sweep_file import read_sweep_file, where_of
from mtbrl.pipeline.sweep_record import (RECORD, check_same_trials, read_record, record_path,
                                         write_record)
from mtbrl.pipeline.trials import Plan, Trial, trial_dir, trial_name

DOMAINS = ("grid_search", "choice", "uniform", "loguniform")
KINDS = ("stage2", "transfer")


@dataclass
class SweepSpec:
    """One experiment of the paper: distributions x grid x seeds, on one preset."""

    path: str
    experiment: str
    distributions: list[str]
    preset: str = "quickstart"
    kind: str = "stage2"
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    data_seeds: list[int] = field(default_factory=lambda: [0])
    grids: list[dict[str, Any]] = field(default_factory=lambda: [{}])  # the union of their points
    set: dict[str, Any] = field(default_factory=dict)
    num_samples: int = 1
    max_concurrent_trials: int | None = None
    workers_per_trial: int = 1
    # 1-CPU bundles per trial for its evaluation (and transfer) tasks, which then overlap with
    # training; 0: an in-process trial evaluates in its own process and holds 1 CPU in all
    children_per_trial: int = 1
    # stage2.cpus_per_worker of every trial (an int), or per method ({method: cpus}, the others
    # keep their preset's): the CPUs an in-process trial holds and trains on. A sweep-level key
    # like the two above: where a trial runs, not what it is, so no trial's params or name
    cpus_per_worker: int | dict[str, int] | None = None
    in_process: bool | None = None
    description: str = ""
    bases: list[str] = field(default_factory=list)  # the `base:` chain it was read through

    @property
    def where(self) -> str:
        return where_of(self.path, self.bases)

    @property
    def runs_in_process(self) -> bool:
        return self.workers_per_trial == 1 if self.in_process is None else self.in_process

    @property
    def n_trials(self) -> int:
        """How many trials Tune runs: every grid point (the grids' union) of every
        (distribution, seed, data seed), num_samples times (each drawing the sampled entries
        afresh)."""
        return len(self.trials())

    def base_config(self, distribution: str, seed: int = 0, data_seed: int = 0) -> ExperimentConfig:
        key = (distribution, seed, data_seed)
        cache = self.__dict__.setdefault("_bases", {})
        if key not in cache:  # the preset is read once per (distribution, seeds)
            cfg = load_preset(self.preset, distribution, seed=seed, data_seed=data_seed)
            fixed = {**self.set, "stage2.num_workers": self.workers_per_trial}
            cache[key] = cfg.replace(fixed, where=f"{self.where}: set")
        return cache[key]

    def points(self) -> list[dict[str, Any]]:
        """The trial points: every grid's grid_search values expanded (a union over grids).
        Each point is {"kind": ..., "overrides": {...}}; sampled domains stay in `sampled`."""
        out = []
        for grid in self.grids:
            fixed = {k: v for k, v in grid.items() if k != "kind" and not _is_sampled(v)}
            keys = list(fixed)
            combos = itertools.product(*(_expand(fixed[k]) for k in keys))
            out += [{"kind": grid.get("kind", self.kind), "overrides": dict(zip(keys, c))} for c in combos]
        return out

    def sampled(self) -> dict[str, Any]:
        """choice / uniform / loguniform entries (only with a single grid): drawn by Tune."""
        return {k: v for k, v in self.grids[0].items() if _is_sampled(v)} if len(self.grids) == 1 else {}

    def settings(self) -> tuple[str, ...]:
        """The dotted keys the sweep varies or sets in a grid: columns of its results."""
        keys = {k for g in self.grids for k in g if k != "kind"}
        return tuple(sorted(keys))

    def trials(self) -> list[Trial]:
        """Every trial, its config resolved once: distributions x seeds x data seeds x grid
        points x num_samples. Sampled entries are left to Tune (`Trial.sampled`). Grids are a
        union: a point two grids give is one trial; where a stage-2 grid and a transfer grid give
        the same point (the same method and settings), the transfer trial's name ends in
        '-transfer' (names hash the point, not the kind; one trial would take the other's place)."""
        out: dict[str, Trial] = {}
        sampled = tuple(self.sampled())
        samples = [None] if self.num_samples == 1 else list(range(self.num_samples))
        for d in self.distributions:
            for s in self.seeds:
                for ds in self.data_seeds:
                    base = self.base_config(d, s, ds)
                    for p in self.points():
                        cfg = base.replace(p["overrides"], where=f"{self.where}: grid")
                        params = {"distribution": d, "seed": s, "data_seed": ds,
                                  **as_resolved(cfg, p["overrides"])}  # before placement
                        cfg = self.placed(cfg)
                        for k in samples:
                            name = trial_name(cfg.distribution, cfg.method, cfg.seed, params, k)
                            trial = Trial(name, p["kind"], params, cfg, k, sampled)
                            if name in out and out[name].kind != trial.kind:
                                if trial.kind == "stage2":  # it keeps the plain name
                                    trial, out[name] = out[name], trial
                                trial = replace(trial, name=f"{name}-{trial.kind}")
                            out.setdefault(trial.name, trial)
        return list(out.values())

    def placed(self, cfg: ExperimentConfig) -> ExperimentConfig:
        """`cfg` with the CPUs `cpus_per_worker` gives its method (unchanged without one)."""
        cpus = self.cpus_per_worker
        if isinstance(cpus, dict):
            cpus = cpus.get(cfg.method)
        if cpus is None or cpus == cfg.stage2.cpus_per_worker:
            return cfg
        return cfg.replace({"stage2.cpus_per_worker": cpus}, where=f"{self.where}: cpus_per_worker")

    def check_sampled(self) -> None:
        """Type-check every candidate value of the sampled entries (the ends of a range)."""
        for key, value in self.sampled().items():
            for candidate in _bounds(value):
                for d in self.distributions:
                    self.base_config(d).replace({key: candidate}, where=f"{self.where}: grid")


def as_resolved(cfg: ExperimentConfig, overrides: dict[str, Any]) -> dict[str, Any]:
    """A grid point's scalar values as the config resolved them (2 for a float setting is 2.0,
    '3e-4' is 0.0003): a trial's name hashes its point, so the same settings written another way
    keep the name their trial started with (and Tune's columns one type each)."""
    out = {}
    for key, value in overrides.items():
        resolved = setting_value(cfg, key)
        scalar = isinstance(resolved, (bool, int, float, str)) or resolved is None
        out[key] = resolved if scalar else value
    return out


def _is_sampled(value: Any) -> bool:
    return isinstance(value, dict) and next(iter(value), None) in ("choice", "uniform", "loguniform")


def _expand(value: Any) -> list:
    return list(value["grid_search"]) if isinstance(value, dict) else [value]


def _bounds(value: Any) -> list:
    return list(next(iter(value.values())))


def load_sweep(path: str | Path) -> SweepSpec:
    """Parse and validate a sweep file; every mistake is one ConfigError naming file and key."""
    path = Path(path)
    raw, bases = read_sweep_file(path)
    where = where_of(path, bases)
    dists = raw.get("distributions", raw.get("distribution"))
    dists = [dists] if isinstance(dists, str) else dists
    if not dists or not all(isinstance(d, str) for d in dists):
        raise ConfigError(f"{where}: 'distributions' must name one or more task distributions")
    spec = SweepSpec(path=str(path), bases=bases,
                     experiment=_typed(raw, "experiment", str, path.stem, where),
                     distributions=list(dists), preset=_typed(raw, "preset", str, "quickstart", where),
                     kind=_typed(raw, "kind", str, "stage2", where),
                     seeds=_int_list(raw, "seeds", [0, 1, 2], where),
                     data_seeds=_int_list(raw, "data_seeds", [0], where),
                     grids=_grids(raw, where), set=_typed(raw, "set", dict, {}, where),
                     num_samples=_typed(raw, "num_samples", int, 1, where),
                     max_concurrent_trials=_typed(raw, "max_concurrent_trials", int, None, where),
                     workers_per_trial=_typed(raw, "workers_per_trial", int, 1, where),
                     children_per_trial=_typed(raw, "children_per_trial", int, 1, where),
                     cpus_per_worker=_cpus(raw, where),
                     in_process=_typed(raw, "in_process", bool, None, where),
                     description=_typed(raw, "description", str, "", where))
    name = spec.experiment
    if not name.strip() or name in (".", "..") or any(c in name for c in "/\\\0"):
        raise ConfigError(f"{where}: 'experiment' must be one folder name (no '/', not '..'): "
                          f"it names results/<experiment> inside --root; got '{name}'")
    for key in ("num_samples", "max_concurrent_trials", "workers_per_trial"):
        if getattr(spec, key) is not None and getattr(spec, key) < 1:
            raise ConfigError(f"{where}: '{key}' must be an integer >= 1, got {getattr(spec, key)}")
    if spec.preset not in PRESETS:
        raise ConfigError(f"{where}: preset must be one of {list(PRESETS)}, got '{spec.preset}'")
    if spec.kind not in KINDS:
        raise ConfigError(f"{where}: kind must be one of {list(KINDS)}, got '{spec.kind}'")
    for key in ("num_samples", "workers_per_trial"):
        if getattr(spec, key) < 1:
            raise ConfigError(f"{where}: '{key}' must be at least 1, got {getattr(spec, key)}")
    if spec.children_per_trial < 0:
        raise ConfigError(f"{where}: 'children_per_trial' must be at least 0, "
                          f"got {spec.children_per_trial}")
    if spec.children_per_trial == 0 and (not spec.runs_in_process or "transfer" in
                                         {g.get("kind", spec.kind) for g in spec.grids}):
        raise ConfigError(f"{where}: 'children_per_trial: 0' (evaluations in the trial's own "
                          "process) needs stage-2 trials that run in-process (in_process, "
                          "by default with workers_per_trial 1), no transfer trials")
    for i, grid in enumerate(spec.grids):
        name = "grid" if "grid" in raw else f"grids[{i}]"
        kind = grid.get("kind", spec.kind)
        if kind not in KINDS:
            raise ConfigError(f"{where}: {name}.kind must be one of {list(KINDS)}, got '{kind}'")
        for key, value in grid.items():
            if key != "kind":
                _check_domain(value, f"{where}: {name}.{key}")
        if len(spec.grids) > 1 and any(_is_sampled(v) for v in grid.values()):
            raise ConfigError(f"{where}: {name}: choice/uniform/loguniform need a single grid")
    spec.trials()  # every grid value type-checked against the config, for every distribution
    spec.check_sampled()
    return spec


def _grids(raw: dict, where: str) -> list[dict]:
    if "grid" in raw and "grids" in raw:
        raise ConfigError(f"{where}: give 'grid' or 'grids', not both")
    grids = raw.get("grids", [raw.get("grid") or {}])
    if not isinstance(grids, list) or not grids or not all(isinstance(g, dict) for g in grids):
        raise ConfigError(f"{where}: 'grids' must be a list of mappings (dotted key -> values)")
    return grids


def _check_domain(value: Any, where: str) -> None:
    if not isinstance(value, dict):
        return
    if len(value) != 1 or next(iter(value)) not in DOMAINS:
        raise ConfigError(f"{where} must be a value or one of {{{', '.join(DOMAINS)}: [...]}}, "
                          f"got {value!r}")
    name, values = next(iter(value.items()))
    if not isinstance(values, list) or not values or (
            name in ("uniform", "loguniform") and len(values) != 2):
        raise ConfigError(f"{where}.{name} needs a list"
                          + (" [low, high]" if name in ("uniform", "loguniform") else " of values"))
    if name in ("uniform", "loguniform"):
        low, high = values
        numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
        if not numbers or not low < high or (name == "loguniform" and low <= 0):
            raise ConfigError(f"{where}.{name} needs numbers [low, high] with "
                              f"{'0 < low' if name == 'loguniform' else 'low'} < high, "
                              f"got {values!r}")


def _typed(raw: dict, key: str, tp: type, default: Any, where: str) -> Any:
    if key not in raw or raw[key] is None:
        return default
    value = raw[key]
    if not isinstance(value, tp) or (tp is int and isinstance(value, bool)):
        raise ConfigError(f"{where}: '{key}' must be {tp.__name__}, got {value!r}")
    return value


def _cpus(raw: dict, where: str) -> int | dict[str, int] | None:
    """`cpus_per_worker`: an integer >= 1, or a mapping of method names to such integers."""
    from mtbrl.methods import METHODS

    value = raw.get("cpus_per_worker")
    if value is None:
        return None
    counts = value.values() if isinstance(value, dict) else [value]
    if not all(isinstance(c, int) and not isinstance(c, bool) and c >= 1 for c in counts):
        raise ConfigError(f"{where}: 'cpus_per_worker' must be an integer >= 1 or a mapping of "
                          f"methods to integers >= 1, got {value!r}")
    unknown = sorted(set(value) - set(METHODS)) if isinstance(value, dict) else []
    if unknown:
        raise ConfigError(f"{where}: cpus_per_worker: unknown method '{unknown[0]}'; expected "
                          f"one of: {', '.join(METHODS)}")
    return value


def _int_list(raw: dict, key: str, default: list[int], where: str) -> list[int]:
    value = raw.get(key, default)
    if not isinstance(value, list) or not value or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in value):
        raise ConfigError(f"{where}: '{key}' must be a non-empty list of integers, got {value!r}")
    return value


def stage01_key(cfg: ExperimentConfig) -> str:
    """What stages 0-1 read: distribution, data seed, training tasks, env, collection, teachers."""
    return stable_hash({"d": cfg.distribution, "s": cfg.data_seed, "n": cfg.n_train_tasks,
                        "e": key_dict(cfg.env), "c": key_dict(cfg.collect), "t": key_dict(cfg.teachers)})


def stage01_configs(trials: list[Trial]) -> dict[str, ExperimentConfig]:
    """One config per distinct stage 0-1 key of the trials."""
    out: dict[str, ExperimentConfig] = {}
    for t in trials:
        out.setdefault(stage01_key(t.cfg), t.cfg)
    return out


def results_dir(root: Path, experiment: str) -> Path:
    return root / "results" / experiment


LOCK_FILE = ".driver.lock"  # held (flock) by the one live driver of results/<experiment>
TABLE = "metrics.parquet"  # results/<experiment>/: the sweep's results table (parts per trial)


def check_recorded(spec: SweepSpec, root: Path, trials: list[Trial], resume: bool) -> dict | None:
    """run_sweep's check of the trials against the record of the sweep's last start
    (sweep_record.check_same_trials), reading only: a command that works before run_sweep
    (the quickstart's stages 0-1) refuses first. Returns that record where trials have
    started (they continue under it), else None."""
    out, runs = results_dir(root, spec.experiment), trial_dir(root, spec.experiment)
    info_path = record_path(out)
    info = read_record(info_path, resume)
    started = check_same_trials(info_path, info, trials, spec.where, runs, resume, spec.sampled(),
                                out / TABLE)
    return info if started else None


def run_sweep(path: str | Path, root: str | Path, resume: bool = False, address: str | None = None,
              storage: str | None = None, show: bool = True) -> Path:
    """Run (or resume) the sweep of `path`; returns the results folder. Raises TrainingError
    naming every failed trial and its error line after the others have finished. One live
    driver per experiment: a second one on the same results folder is refused before it writes."""
    from mtbrl.pipeline import results
    from mtbrl.pipeline.runtime import check_workspace, ensure_ray, gpu_request
    from mtbrl.pipeline.stages import ensure_stages
    from mtbrl.pipeline.tune_job import launch

    spec = load_sweep(path)  # fails before Ray starts
    root = Path(root).absolute()
    out = results_dir(root, spec.experiment)
    storage = storage or str(root / "runs" / "tune")
    if "://" not in storage and not os.path.isabs(storage):
        raise ConfigError(f"--storage must be an absolute path or a URI, got '{storage}'")
    info_path = record_path(out)
    out.mkdir(parents=True, exist_ok=True)
    with exclusive_lock(out / LOCK_FILE, f"experiment '{spec.experiment}' ({out})"):
        trials = spec.trials()
        previous = check_recorded(spec, root, trials, resume)  # before anything is written
        write_record(info_path, path, root, storage, spec.experiment, trials, spec.sampled(),
                     previous)
        ensure_ray(address)
        check_workspace(str(root))
        made = {key: ensure_stages(cfg, root, show=show)
                for key, cfg in stage01_configs(trials).items()}
        times = {}
        for t in trials:
            stages = made[stage01_key(t.cfg)]
            times[t.name] = (stages.stage0_s, stages.stage1_s, json.dumps(
                {"data": stages.data_dir.name, "teachers": [s["keys"] for s in stages.teachers]},
                sort_keys=True))
        first = trials[0].cfg  # an in-process trial holds its stage-2 worker's GPU share
        gpus = gpu_request(first.stage2.gpus_per_worker, first.device,
                           "stage2.gpus_per_worker") if spec.runs_in_process else 0.0
        plan = Plan(spec.experiment, str(root), str(out / TABLE),
                    {t.name: t for t in trials}, spec.settings(), spec.runs_in_process,
                    spec.workers_per_trial, spec.children_per_trial, times, gpus)
        results.prepare(plan.table)
        grid = launch(spec, plan, storage, out, resume=resume, show=show)
    failed = [(name, line) for name, line in grid if line is not None]
    if failed:
        raise TrainingError(f"sweep {spec.experiment}: {len(failed)} of {len(grid)} trials failed "
                            "(rerun with --resume to retry them): " + "; ".join(
                                f"{name}: {line}" for name, line in failed))
    return out


def resume_sweep(directory: str | Path, address: str | None = None, show: bool = True) -> Path:
    """`mtbrl resume DIR`: continue the sweep whose results folder is DIR."""
    info_path = record_path(directory)
    if not info_path.exists():
        raise MtbrlError(f"{directory}: no {RECORD}; give the results folder of a sweep "
                         "(results/<experiment>)")
    info = json.loads(info_path.read_text())
    return run_sweep(info["path"], info["root"], resume=True, address=address,
                     storage=info["storage"], show=show)
