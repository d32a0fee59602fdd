"""Reading a sweep file's keys: the top-level keys a sweep file may have, checked per file, and
its `base:` chain resolved, so a file that reruns another's settings on other seeds or another
schedule names that file instead of copying its `set:` block. pipeline/sweep.py validates what
this returns and resolves the trials."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mtbrl.configio import read_yaml
from mtbrl.errors import ConfigError

TOP_KEYS = {"experiment", "description", "kind", "distribution", "distributions", "preset", "seeds",
            "data_seeds", "grid", "grids", "set", "num_samples", "max_concurrent_trials",
            "workers_per_trial", "children_per_trial", "cpus_per_worker", "in_process", "base"}
# keys a file replaces as a group when it gives any of them (its grid replaces the base's grids)
ALTERNATIVES = ({"grid", "grids"}, {"distribution", "distributions"})


def sweep_mapping(path: str | Path) -> dict[str, Any]:
    """The keys of a sweep file with its `base:` resolved. `base: FILE` (relative to the file's
    folder) takes every key of FILE, itself possibly based, but its `experiment` and
    `description` (each file names and describes its own results folder): the file's own keys
    replace the base's (a key left empty is not given), except `set:`, whose entries are merged
    key by key (the file's win)."""
    return read_sweep_file(Path(path))[0]


def where_of(path: str | Path, bases: list[str]) -> str:
    """The file for error messages: a value a base gave is reported against the file that was
    run, naming its bases."""
    return f"{path} (with base {', '.join(bases)})" if bases else str(path)


def read_sweep_file(path: str | Path, chain: tuple[Path, ...] = ()) -> tuple[dict[str, Any], list[str]]:
    """sweep_mapping's keys and the chain of bases they came through (for error messages)."""
    path = Path(path)
    raw = read_yaml(path, "sweep") or {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: a sweep file is a mapping of keys, got {type(raw).__name__}")
    for key in raw:
        if key not in TOP_KEYS:
            raise ConfigError(f"{path}: unknown key '{key}'; expected one of: {', '.join(sorted(TOP_KEYS))}")
    raw = {k: v for k, v in raw.items() if v is not None}
    base = raw.pop("base", None)
    if base is None:
        return raw, []
    if not isinstance(base, str) or not base.strip():
        raise ConfigError(f"{path}: 'base' must name a sweep file (relative to {path.parent}), "
                          f"got {base!r}")
    base_path = (path.parent / base).resolve()
    chain = (*chain, path.resolve())
    if base_path in chain:
        raise ConfigError(f"{path}: 'base' {base} leads back to {base_path}: a cycle of bases")
    if not base_path.is_file():
        raise ConfigError(f"{path}: 'base' {base}: no sweep file {base_path}")
    inherited, bases = read_sweep_file(base_path, chain)
    for key in ("experiment", "description"):
        inherited.pop(key, None)
    for group in ALTERNATIVES:
        if group & raw.keys():
            for key in group:
                inherited.pop(key, None)
    merged = {**inherited, **raw}
    if isinstance(inherited.get("set"), dict) and isinstance(raw.get("set"), dict):
        merged["set"] = {**inherited["set"], **raw["set"]}
    return merged, [str(base_path), *bases]
