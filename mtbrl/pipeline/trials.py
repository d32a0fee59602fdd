"""One trial of a sweep, resolved once on the driver: its name, kind, the values that
distinguish it and its full config; and the plan every trial of a sweep shares.

The driver builds every `Trial` from the sweep file before Tune starts (`SweepSpec.trials`);
Tune's search space holds only each trial's name and its swept values (one column per dotted
key in Tune's own tables), and the trainable and the results callback look the trial up by name.
Values Tune draws (choice/uniform/loguniform) are applied once, where the trial starts.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from mtbrl.config import ExperimentConfig, stable_hash
from mtbrl.pipeline.results import STAGE2_SECTIONS

TRIAL_KEY = "trial"  # the search-space entry that names the trial


def trial_dir(root: str | Path, experiment: str, trial_id: str = "") -> Path:
    """A sweep trial's run folder, made when it starts (pipeline/tune_job.py's trial_fn); with
    no `trial_id`, the folder of the experiment's trials."""
    return Path(root) / "runs" / "sweeps" / experiment / trial_id


def trial_name(distribution: str, method: str, seed: int, params: dict, sample: int | None = None) -> str:
    """Stable across restores: the same trial always resumes the same folder."""
    tail = "" if sample is None else f"-sample{sample}"
    return f"{distribution}-{method}-seed{seed}-{stable_hash(params)[:10]}{tail}"


@dataclass(frozen=True)
class Trial:
    """A trial: `params` are the values that distinguish it (distribution, seeds, grid point);
    `sampled` the keys Tune draws for it, applied by `draw`."""

    name: str
    kind: str
    params: dict
    cfg: ExperimentConfig
    sample: int | None = None
    sampled: tuple[str, ...] = ()

    def drawn(self, values: dict[str, Any]) -> tuple[str, dict]:
        """The name and params after Tune drew `values` (no config is built)."""
        if not values:
            return self.name, self.params
        params = {**self.params, **values}
        method = values.get("method", self.cfg.method)
        return trial_name(self.cfg.distribution, method, self.cfg.seed, params, self.sample), params

    def draw(self, values: dict[str, Any]) -> "Trial":
        """This trial with Tune's drawn `values` applied to its config (once, in the trial)."""
        if not values:
            return self
        name, params = self.drawn(values)
        return replace(self, name=name, params=params, cfg=self.cfg.replace(values, where=name),
                       sampled=())

    @property
    def stage2_key(self) -> str:
        """The settings stage 2 reads (not transfer's): the trained policy's cache key."""
        return self.cfg.section_hash(*STAGE2_SECTIONS)


@dataclass
class Plan:
    """What every trial of one sweep needs; built once by the driver, shipped to trials once
    (tune.with_parameters) and kept by the results callback."""

    experiment: str
    root: str
    table: str  # the results table of the sweep's rows (path or URI)
    trials: dict[str, Trial]
    settings: tuple[str, ...] = ()  # the dotted keys the sweep varies: results columns
    in_process: bool = True
    workers: int = 1
    children: int = 1  # 1-CPU bundles a trial reserves for its child tasks
    stage_times: dict = field(default_factory=dict)  # trial name -> (stage0_s, stage1_s, hashes)
    gpus: float = 0.0  # an in-process trial's GPU share (its stage-2 worker's, gpu_request)

    def trial(self, config: dict) -> Trial:
        """The trial Tune's `config` names, with Tune's drawn values applied."""
        base = self.trials[config[TRIAL_KEY]]
        return base.draw({k: config[k] for k in base.sampled})

    def name(self, config: dict) -> tuple[Trial, str, dict]:
        """The trial, its final name and params, without building its config (driver side)."""
        base = self.trials[config[TRIAL_KEY]]
        name, params = base.drawn({k: config[k] for k in base.sampled})
        return base, name, params
