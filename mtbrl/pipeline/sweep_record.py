"""sweep.json: what a sweep's results folder records of how it was started (the sweep file, the
workspace, Tune's storage, the number of trials, each trial's kind and resolved config, and the
mtbrl that resolved them), and the check that a resume (`mtbrl sweep --resume`, `mtbrl resume`,
a rerun `mtbrl quickstart`), or a fresh start into the same results folder, runs the same
trials. A trial's name hashes only what tells it apart from its siblings (its grid point and
seeds), not the `set:` block, a base file's settings or the preset, so without the check an
edited file, base or preset would let Tune keep the finished trials' results and train the
others under other settings, in one results table. Entries Tune draws (choice / uniform /
loguniform) are recorded as their domains: a trial's config holds only the preset's value there,
and its run folder is named after what was drawn.
Settings that say where a trial runs, not what it computes (PLACEMENT), are not compared: a
sweep resumed on another machine may change them. Until a trial has started (its run folder
exists, or its rows are in the results table) any change is taken: nothing would be mixed."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mtbrl import __version__
from mtbrl.config import key_dict
from mtbrl.errors import ConfigError, MtbrlError
from mtbrl.fileio import write_atomic_text
from mtbrl.pipeline.results import git_commit

FORMAT = 2  # sweep.json of a sweep this version can resume
RECORD = "sweep.json"  # the record's name in a sweep's results folder
SHOWN = 6  # changed settings an error lists before "and N more"
# of the records' "configs" (what resolved_configs leaves in): a record of another is not compared;
# 2 added each drawn trial's "sampled" domains, a record of 1 is compared without them
CONFIGS_FORMAT = 2
COMPARED_FORMATS = (1, 2)
# where a trial runs (devices, CPU and GPU shares, compilation), not what it computes
PLACEMENT = ("device", "stage2.cpus_per_worker", "stage2.gpus_per_worker", "collect.num_gpus",
             "teachers.num_gpus", "transfer.num_gpus", "distill.compile")


def record_path(folder: str | Path) -> Path:
    """The record of the sweep whose results folder is `folder`."""
    return Path(folder) / RECORD


def resolved_configs(trials, domains: dict[str, Any] | None = None) -> dict[str, Any]:
    """Trial name -> its kind and its config as the caches key it (`key_dict`: settings added
    later at their defaults and how often work saves itself left out) but PLACEMENT, and under
    "sampled" the `domains` (the sweep's drawn entries) of the keys Tune draws for it, as JSON
    would read it back."""
    out = {}
    for t in trials:
        cfg = key_dict(t.cfg)
        for dotted in PLACEMENT:
            *parents, leaf = dotted.split(".")
            section = cfg
            for key in parents:
                section = section.get(key, {})
            section.pop(leaf, None)
        drawn = {k: (domains or {}).get(k) for k in t.sampled}
        out[t.name] = {"trial_kind": t.kind, **({"sampled": drawn} if drawn else {}), **cfg}
    return json.loads(json.dumps(out, default=str))


def mtbrl_version() -> str:
    commit = git_commit()
    return f"{__version__} ({commit})" if commit else __version__


def read_record(info_path: Path, resume: bool) -> dict[str, Any] | None:
    """The record the sweep's last start wrote (None: none was written); on resume one of an
    older format is refused (its Tune state is another version's), on a fresh start it is
    returned for check_same_trials to compare what it can."""
    if not info_path.exists():
        return None
    info = json.loads(info_path.read_text())
    if info.get("format") != FORMAT and resume:
        raise MtbrlError(f"{info_path}: this sweep was started by an older mtbrl, whose Tune "
                         "state this version cannot resume; move the folder aside and run it "
                         "afresh")
    return info


def recorded_configs(info: dict[str, Any]) -> dict[str, Any] | None:
    """The record's trial name -> kind and config, None when it has none in a layout this
    version compares (COMPARED_FORMATS)."""
    if info.get("configs_format") not in COMPARED_FORMATS:
        return None
    return info.get("configs")


def started_in(runs: Path, table: Path | None = None) -> Path | None:
    """Where the sweep's trials are seen to have started: `runs` (runs/sweeps/<experiment>) when
    a run folder is in it, else the results `table` when it holds rows (run folders deleted, the
    table kept), else None."""
    if runs.is_dir() and any(p.is_dir() for p in runs.iterdir()):
        return runs
    if table is not None and (table.is_file() or any(p.is_file() for p in table.rglob("*"))):
        return table
    return None


def check_same_trials(info_path: Path, info: dict[str, Any] | None, trials, where: str,
                      runs: Path, resume: bool = False,
                      domains: dict[str, Any] | None = None, table: Path | None = None
                      ) -> Path | None:
    """Once a trial has started (a folder in `runs`, runs/sweeps/<experiment>), the sweep file
    (with its bases and the preset) must still give the trials the sweep started with, setting
    for setting, otherwise one ConfigError naming the file and what changed: on resume, and on
    a fresh start too, whose trials write into the same results table (rows the new settings do
    not rewrite, such as later epochs or trials no longer in the grid, would stay beside them).
    Once a trial has started, a resume whose record is gone is refused too (nothing is left to
    check against), and so is a fresh start whose record is gone or holds no configs this
    version compares, or whose sweep draws entries (Tune would draw them afresh: new trials
    beside the drawn ones' rows); a resume from a record written before configs were recorded
    is not checked. A trial has started when any folder is in `runs` (a drawn trial's is named
    after its draw, not after the name the record keys it by) or the results `table` has rows
    (`started_in`). Returns where trials were seen to have started (None: none had)."""
    seen = started_in(runs, table)
    if seen is None:
        return None  # nothing started: nothing to mix
    aside = f"move {info_path.parent} and {runs} aside to start afresh"
    before = None if info is None else recorded_configs(info)
    if info is None and resume:
        raise ConfigError(f"{where}: cannot resume: {info_path} is gone but trials have "
                          f"started in {seen}; restore it, or {aside}")
    if not resume and before is None:
        what = "is gone" if info is None else "records no settings this mtbrl compares"
        raise ConfigError(f"{where}: cannot start afresh beside the trials started in {seen}: "
                          f"{info_path} {what}, so their settings cannot be checked; --resume "
                          f"to continue them, or {aside}")
    if not resume and domains:
        raise ConfigError(f"{where}: cannot start afresh beside the drawn trials started in "
                          f"{seen}: Tune would draw {', '.join(sorted(domains))} afresh; "
                          f"--resume to continue them, or {aside}")
    if before is None:
        return seen
    now = resolved_configs(trials, domains)
    if info.get("configs_format") == 1:  # recorded before the drawn entries' domains
        now = {name: {k: v for k, v in c.items() if k != "sampled"} for name, c in now.items()}
    if now == before:
        return seen
    parts = []
    added, removed = sorted(now.keys() - before.keys()), sorted(before.keys() - now.keys())
    params = {**info.get("params", {}), **{t.name: t.params for t in trials}}
    for label, names in (("added", added), ("gone", removed)):
        if names:
            parts.append(f"{len(names)} trials {label}: "
                         + ", ".join(_named(n, params.get(n)) for n in names[:3])
                         + (" ..." if len(names) > 3 else ""))
    changes: list[str] = []
    for name in sorted(now.keys() & before.keys()):
        for change in differences(before[name], now[name]):
            if change not in changes:
                changes.append(change)
    if changes:
        more = f" and {len(changes) - SHOWN} more" if len(changes) > SHOWN else ""
        parts.append("settings changed: " + "; ".join(changes[:SHOWN]) + more)
    version, this = info.get("mtbrl"), mtbrl_version()
    if version and version != this:
        parts.append(f"recorded by mtbrl {version}, this is {this}: presets may differ")
    raise ConfigError(f"{where}: no longer gives the trials {info_path} was started with "
                      f"({'; '.join(parts)}); restore the file, its bases or that mtbrl to resume, "
                      f"or {aside}")


def _named(name: str, params: dict | None) -> str:
    """A trial's name and, where known, the values its hash stands for."""
    if not params:
        return name
    return f"{name} ({' '.join(f'{k}={v}' for k, v in params.items() if k != 'distribution')})"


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
                 trials, domains: dict[str, Any] | None = None,
                 previous: dict[str, Any] | None = None) -> None:
    """sweep.json at a start: "mtbrl" is the version that resolved the configs now, "started_by"
    the one whose start the trials go back to (kept from `previous`, the record of a sweep whose
    trials have started and passed check_same_trials; records before it: its "mtbrl")."""
    this = mtbrl_version()
    first = (previous or {}).get("started_by") or (previous or {}).get("mtbrl") or this
    write_atomic_text(info_path, json.dumps(
        {"path": str(Path(path).absolute()), "root": str(root), "storage": storage,
         "experiment": experiment, "format": FORMAT, "trials": len(trials),
         "mtbrl": this, "started_by": first, "configs_format": CONFIGS_FORMAT,
         "configs": resolved_configs(trials, domains),
         "params": json.loads(json.dumps({t.name: t.params for t in trials}, default=str))},
        indent=1))
