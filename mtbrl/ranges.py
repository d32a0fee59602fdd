"""The range of every numeric setting, checked when a config is built (before anything runs),
and the values of the device setting and the GPU requests (`check_resources`).

`RANGES` holds one rule per field name (the same name means the same thing in every section of
the config, e.g. every `lr` is > 0); a dotted path may override it. A test checks that every
numeric setting of every preset has a rule, so a new setting cannot slip in unchecked.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, fields, is_dataclass
from typing import Any

from mtbrl.errors import ConfigError


@dataclass(frozen=True)
class Range:
    """The values a numeric setting may take: [low, high], either end open or absent; a float
    setting must also be finite."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    integer: bool = False

    def __contains__(self, value: float) -> bool:
        if isinstance(value, float) and not math.isfinite(value):
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return self.high is None or (value < self.high if self.high_open else value <= self.high)

    def __str__(self) -> str:
        kind = "an integer" if self.integer else "a finite number"
        if self.high is None:
            return f"{kind} {'>' if self.low_open else '>='} {self.low:g}"
        return (f"{kind} in {'(' if self.low_open else '['}{self.low:g}, "
                f"{self.high:g}{')' if self.high_open else ']'}")


COUNT = Range(1, integer=True)  # sizes, steps, episodes: at least one
NON_NEGATIVE_INT = Range(0, integer=True)
POSITIVE = Range(0, low_open=True)
NON_NEGATIVE = Range(0)
RATE = Range(0, 1, low_open=True)  # tau, Polyak rates: (0, 1]
DISCOUNT = Range(0, 1, high_open=True)
FRACTION = Range(0, 1)

# Every numeric setting's range, by field name; a dotted path overrides the name.
RANGES: dict[str, Range] = {
    "seed": NON_NEGATIVE_INT, "data_seed": NON_NEGATIVE_INT, "n_train_tasks": COUNT,
    "hidden": COUNT, "lr": POSITIVE, "tau": RATE, "gamma": DISCOUNT, "batch_size": COUNT,
    "init_alpha": POSITIVE, "reward_scale": POSITIVE, "policy_target_rate": RATE,
    "interactions": COUNT, "sac_steps": COUNT, "random_steps": NON_NEGATIVE_INT,
    "updates_per_step": COUNT, "horizon": COUNT, "tasks_per_worker": COUNT, "phi": NON_NEGATIVE,
    "lmbda": FRACTION, "n_candidates": COUNT, "steps": COUNT, "eval_every": COUNT,
    "eval_episodes": COUNT, "members": COUNT, "checkpoint_every": COUNT, "latent_dim": COUNT,
    "context_size": COUNT, "beta": NON_NEGATIVE, "margin": NON_NEGATIVE,
    "reward_threshold": POSITIVE, "next_state_threshold": POSITIVE, "nr_contexts": COUNT,
    "full_context_size": COUNT, "kl_weight": NON_NEGATIVE, "epochs": COUNT,
    "policy_mean_reg": NON_NEGATIVE, "policy_log_std_reg": NON_NEGATIVE,
    "steps_per_epoch": COUNT, "num_workers": NON_NEGATIVE_INT,  # 0: in-process, no Train job
    "cpus_per_worker": COUNT, "single_task_index": NON_NEGATIVE_INT, "episodes": COUNT,
    "report_from": COUNT, "max_tasks": COUNT, "imitation_transitions": COUNT,
    "imitation_steps": NON_NEGATIVE_INT, "env_steps": COUNT, "warmup_steps": NON_NEGATIVE_INT,
    "num_gpus": NON_NEGATIVE, "gpus_per_worker": NON_NEGATIVE,  # GPUs per Ray task / Train worker
    # null (None) means "as the full protocol"; a value must be a count
    "intermediate_episodes": COUNT, "intermediate_report_from": COUNT,
    "intermediate_max_tasks": COUNT,
    "collect.checkpoint_every": NON_NEGATIVE_INT,  # 0: stage 0 saves no checkpoint
}


def range_of(path: str) -> Range | None:
    """The rule of dotted setting `path` (a `*_hidden` layer width uses the "hidden" rule)."""
    name = path.rsplit(".", 1)[-1]
    return RANGES.get(path) or RANGES.get(name) or (RANGES["hidden"] if name.endswith("_hidden")
                                                     else None)


def numeric_settings(obj: Any, path: str = "") -> list[tuple[str, Any]]:
    """(dotted path, value) of every int or float setting of a config tree; a tuple of numbers
    (layer widths) is one setting."""
    out = []
    for f in fields(obj):
        value, dotted = getattr(obj, f.name), f"{path}{f.name}"
        if is_dataclass(value):
            out += numeric_settings(value, dotted + ".")
        elif isinstance(value, tuple) and all(_is_number(v) for v in value):
            out.append((dotted, value))
        elif _is_number(value):
            out.append((dotted, value))
    return out


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_ranges(cfg: Any, where: str) -> None:
    """Every numeric setting in its range (RANGES), floats finite: one ConfigError otherwise."""
    for path, value in numeric_settings(cfg):
        rule = range_of(path)
        for v in value if isinstance(value, tuple) else (value,):
            bad = (isinstance(v, float) and not math.isfinite(v)) or (rule is not None
                                                                       and v not in rule)
            if bad:
                what = f"every entry of {path}" if isinstance(value, tuple) else path
                expected = str(rule) if rule is not None else "a finite number"
                raise ConfigError(f"{where}: {what} must be {expected}, got {v!r}")


DEVICE = re.compile(r"auto|cpu|cuda(:\d+)?")


def check_resources(cfg: Any, where: str) -> None:
    """The device setting is auto, cpu, cuda or cuda:N; a Train job of several workers asks for
    whole GPUs (NCCL needs one per worker). The GPU counts' signs are RANGES' (`check_ranges`)."""
    if not DEVICE.fullmatch(cfg.device):
        raise ConfigError(f"{where}: device must be auto, cpu, cuda or cuda:N, got {cfg.device!r}")
    s2 = cfg.stage2
    if s2.num_workers > 1 and 0 < s2.gpus_per_worker < 1:
        raise ConfigError(f"{where}: stage2.gpus_per_worker={s2.gpus_per_worker} with stage2."
                          f"num_workers={s2.num_workers}: NCCL needs a whole GPU per Train worker "
                          "(fractions are for one-worker trials sharing a GPU)")
