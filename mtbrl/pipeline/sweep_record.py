"""sweep.json: what a sweep's results folder records of how it was started (the sweep file, the
workspace, Tune's storage, the number of trials and each trial's resolved config), and the check
that `--resume` continues the same trials. A trial's name hashes only what tells it apart from
its siblings (its grid point and seeds), not the `set:` block or a base file's settings, so
without the check an edited file or base would let Tune keep the finished trials' results and
train the unfinished ones under other settings, in one results table."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mtbrl.config import key_dict
from mtbrl.errors import ConfigError, MtbrlError
from mtbrl.fileio import write_atomic_text

FORMAT = 2  # sweep.json of a sweep this version can resume
SHOWN = 6  # changed settings an error lists before "and N more"


def resolved_configs(trials) -> dict[str, Any]:
    """Trial name -> its config as the caches key it (`key_dict`: settings added later at their
    defaults and how often work saves itself left out), as JSON would read it back."""
    return json.loads(json.dumps({t.name: key_dict(t.cfg) for t in trials}, default=str))


def read_record(info_path: Path, resume: bool) -> dict[str, Any] | None:
    """The record of the sweep being resumed (None when starting afresh or none was written);
    one of an older format is refused."""
    if not (resume and info_path.exists()):
        return None
    info = json.loads(info_path.read_text())
    if info.get("format") != FORMAT:
        raise MtbrlError(f"{info_path}: this sweep was started by an older mtbrl, whose Tune "
                         "state this version cannot resume; move the folder aside and run it "
                         "afresh")
    return info


def check_same_trials(info_path: Path, info: dict[str, Any] | None, trials, where: str) -> None:
    """On resume: the sweep file (with its bases) must still give the trials the sweep started
    with, setting for setting; otherwise one ConfigError naming the file and what changed.
    A record written before configs were recorded is not checked."""
    before = (info or {}).get("configs")
    if before is None:
        return
    now = resolved_configs(trials)
    if now == before:
        return
    parts = []
    added, removed = sorted(now.keys() - before.keys()), sorted(before.keys() - now.keys())
    if added:
        parts.append(f"trials added: {', '.join(added[:3])}" + (" ..." if len(added) > 3 else ""))
    if removed:
        parts.append(f"trials gone: {', '.join(removed[:3])}" + (" ..." if len(removed) > 3 else ""))
    changes: list[str] = []
    for name in sorted(now.keys() & before.keys()):
        for change in differences(before[name], now[name]):
            if change not in changes:
                changes.append(change)
    if changes:
        more = f" and {len(changes) - SHOWN} more" if len(changes) > SHOWN else ""
        parts.append("settings changed: " + "; ".join(changes[:SHOWN]) + more)
    raise ConfigError(f"{where}: no longer gives the trials {info_path} was started with "
                      f"({'; '.join(parts)}); restore the file and its bases to resume, or run "
                      "the new settings as another experiment (another `experiment:` name)")


def differences(old: Any, new: Any, path: str = "") -> list[str]:
    """'dotted.key old -> new' for each leaf where two config dicts differ."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for key in sorted(old.keys() | new.keys()):
            dotted = f"{path}.{key}" if path else str(key)
            if key not in new:
                out.append(f"{dotted} {old[key]!r} -> (gone)")
            elif key not in old:
                out.append(f"{dotted} (not set) -> {new[key]!r}")
            else:
                out.extend(differences(old[key], new[key], dotted))
        return out
    return [] if old == new else [f"{path} {old!r} -> {new!r}"]


def write_record(info_path: Path, path: str | Path, root: Path, storage: str, experiment: str,
                 trials) -> None:
    write_atomic_text(info_path, json.dumps(
        {"path": str(Path(path).absolute()), "root": str(root), "storage": storage,
         "experiment": experiment, "format": FORMAT, "trials": len(trials),
         "configs": resolved_configs(trials)}, indent=1))
