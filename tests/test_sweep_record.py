"""sweep.json records each trial's resolved config, and `--resume` refuses a sweep file (or a
base of it) that now gives other settings (pipeline/sweep_record.py): trial names hash only what
tells siblings apart, so an edited `set:` would otherwise mix two settings in one results table."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import yaml

from mtbrl.pipeline.sweep import load_sweep
from mtbrl.pipeline.sweep_record import check_same_trials, differences, write_record

REPO = Path(__file__).resolve().parents[1]
TINY = yaml.safe_load((REPO / "tune_configs" / "tiny.yaml").read_text())
ENV = {**os.environ, "PYTHONPATH": str(REPO)}


def write_yaml(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


def started(tmp_path: Path) -> tuple[Path, Path, Path]:
    """A based sweep file and the sweep.json its start wrote."""
    base = write_yaml(tmp_path / "base.yaml", {**TINY, "experiment": "base_run",
                                               "set": {"stage2.epochs": 3}})
    sweep = write_yaml(tmp_path / "edited.yaml", {"base": "base.yaml", "seeds": [0]})
    root = tmp_path / "ws"
    info = root / "results" / "edited" / "sweep.json"
    info.parent.mkdir(parents=True)
    spec = load_sweep(sweep)
    write_record(info, sweep, root, str(root / "runs" / "tune"), spec.experiment, spec.trials())
    return base, sweep, info


def test_resume_refuses_a_sweep_whose_base_now_gives_other_settings(tmp_path):
    base, sweep, info = started(tmp_path)
    recorded = info.read_bytes()
    names = sorted(json.loads(recorded)["configs"])
    assert names == sorted(t.name for t in load_sweep(sweep).trials()) and len(names) == 4
    write_yaml(base, {**TINY, "experiment": "base_run", "set": {"stage2.epochs": 5}})
    assert sorted(t.name for t in load_sweep(sweep).trials()) == names  # same names, other epochs
    out = subprocess.run([sys.executable, "-m", "mtbrl.cli", "sweep", str(sweep), "--root",
                          str(tmp_path / "ws"), "--resume"], capture_output=True, text=True,
                         env=ENV, timeout=120)
    assert out.returncode == 2, out.stderr[-2000:]
    line = out.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    assert line.startswith(f"mtbrl: error: {sweep} (with base {base}): no longer gives the "
                           f"trials {info} was started with (settings changed: "
                           "stage2.epochs 3 -> 5)"), line
    assert info.read_bytes() == recorded  # nothing written, Ray not started
    assert not (tmp_path / "ws" / "runs").exists()


def test_resume_lists_added_trials_and_passes_an_unchanged_file(tmp_path):
    base, sweep, info = started(tmp_path)
    record = json.loads(info.read_text())
    check_same_trials(info, record, load_sweep(sweep).trials(), "x")  # the same file: no error
    check_same_trials(info, {"format": 2}, [], "x")  # a record from before configs: not checked
    write_yaml(sweep, {"base": "base.yaml", "seeds": [0, 1]})
    try:
        check_same_trials(info, record, load_sweep(sweep).trials(), "edited.yaml")
    except Exception as err:  # noqa: BLE001 - the message is what is checked
        assert "trials added: " in str(err) and "seed1" in str(err) and "settings changed" not in str(err)
    else:
        raise AssertionError("a sweep that gained trials was resumed")
    assert differences({"a": {"b": 1, "c": 2}}, {"a": {"b": 1, "d": 2}}) == [
        "a.c 2 -> (gone)", "a.d (not set) -> 2"]
