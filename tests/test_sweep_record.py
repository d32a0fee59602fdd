"""sweep.json records each trial's kind and resolved config, and a resume refuses a sweep file
(or a base of it, or the preset) that now gives other settings once a trial has started
(pipeline/sweep_record.py): trial names hash only what tells siblings apart, so an edited `set:`
would otherwise mix two settings in one results table."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from mtbrl.errors import ConfigError
from mtbrl.pipeline.sweep import load_sweep
from mtbrl.pipeline.sweep_record import check_same_trials, differences, read_record, write_record
from mtbrl.pipeline.trials import trial_dir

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


def refused(sweep: Path, root: Path, *flags: str, command: str = "sweep") -> str:
    """`mtbrl sweep` (or `mtbrl quickstart --sweep`) of `sweep` refused (exit 2): its one error
    line."""
    where = [str(sweep)] if command == "sweep" else ["--sweep", str(sweep)]
    out = subprocess.run([sys.executable, "-m", "mtbrl.cli", command, *where, "--root",
                          str(root), *flags], capture_output=True, text=True, env=ENV, timeout=120)
    assert out.returncode == 2, out.stderr[-2000:]
    line = out.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    return line


def test_resume_refuses_a_sweep_whose_base_now_gives_other_settings(tmp_path):
    base, sweep, info = started(tmp_path)
    recorded = info.read_bytes()
    names = sorted(json.loads(recorded)["configs"])
    assert names == sorted(t.name for t in load_sweep(sweep).trials()) and len(names) == 4
    trial_dir(tmp_path / "ws", "edited", names[0]).mkdir(parents=True)  # as a trial's start does
    write_yaml(base, {**TINY, "experiment": "base_run", "set": {"stage2.epochs": 5}})
    assert sorted(t.name for t in load_sweep(sweep).trials()) == names  # same names, other epochs
    line = refused(sweep, tmp_path / "ws", "--resume")
    assert line.startswith(f"mtbrl: error: {sweep} (with base {base}): no longer gives the "
                           f"trials {info} was started with (settings changed: "
                           "stage2.epochs 3 -> 5)"), line
    assert line.endswith(f"or move {info.parent} and {trial_dir(tmp_path / 'ws', 'edited')} "
                         "aside to start afresh"), line
    assert info.read_bytes() == recorded  # nothing written, Ray not started
    assert not (tmp_path / "ws" / "runs" / "tune").exists()
    # a fresh start into the same folder is refused too: its 3 epochs would sit beside the 5
    assert read_record(info, resume=False) == json.loads(recorded)
    assert "settings changed: stage2.epochs 3 -> 5" in refused(sweep, tmp_path / "ws")
    assert info.read_bytes() == recorded and not (tmp_path / "ws" / "runs" / "tune").exists()
    # and a quickstart of it before its stages 0-1 (which would run under the edited settings)
    assert "settings changed: stage2.epochs 3 -> 5" in refused(sweep, tmp_path / "ws",
                                                               command="quickstart")
    assert info.read_bytes() == recorded and not (tmp_path / "ws" / "data").exists()


def test_resume_names_added_and_gone_trials_and_takes_what_does_not_mix(tmp_path):
    base, sweep, info = started(tmp_path)
    record, runs = json.loads(info.read_text()), trial_dir(tmp_path / "ws", "edited")
    trials = load_sweep(sweep).trials()
    check_same_trials(info, record, trials, "x", runs)  # the same file: no error
    check_same_trials(info, {"format": 2}, [], "x", runs)  # a record from before configs
    check_same_trials(info, {**record, "configs_format": 0}, [], "x", runs)  # of another layout
    write_yaml(sweep, {"base": "base.yaml", "seeds": [1]})
    moved = load_sweep(sweep).trials()
    check_same_trials(info, record, moved, "x", runs)  # no trial started yet: nothing to mix
    trial_dir(tmp_path / "ws", "edited", trials[0].name).mkdir(parents=True)
    # each named with the values its hash stands for (the gone ones' from the record)
    with pytest.raises(ConfigError, match=r"4 trials added: \S+-seed1-\S+ \(seed=1 data_seed=0 "
                                          r"distill\.margin=\S+ method=\w+\), .*; 4 trials gone: "
                                          r"\S+-seed0-\S+ \(seed=0 data_seed=0 distill\.margin"):
        check_same_trials(info, record, moved, "edited.yaml", runs)
    # where a trial runs is not what it computes: another machine may resume it on more CPUs
    write_yaml(sweep, {"base": "base.yaml", "seeds": [0], "cpus_per_worker": 2,
                       "set": {"stage2.epochs": 3, "device": "cpu"}})
    check_same_trials(info, record, load_sweep(sweep).trials(), "x", runs)
    write_yaml(sweep, {"base": "base.yaml", "seeds": [0], "set": {"stage2.epochs": 3,
                                                                  "distill.beta": 0.3}})
    with pytest.raises(ConfigError, match=r"settings changed: distill\.beta 0\.[0-9]+ -> 0\.3\)"):
        check_same_trials(info, record, load_sweep(sweep).trials(), "x", runs)
    assert differences({"a": {"b": 1, "c": 2}}, {"a": {"b": 1, "d": 2}}) == [
        "a.c 2 -> (gone)", "a.d (not set) -> 2"]


def test_resume_refuses_once_a_trial_started_and_the_record_is_gone(tmp_path):
    _, sweep, info = started(tmp_path)
    trials, runs = load_sweep(sweep).trials(), trial_dir(tmp_path / "ws", "edited")
    info.unlink()
    check_same_trials(info, None, trials, "x", runs, resume=True)  # nothing started: a fresh run
    trial_dir(tmp_path / "ws", "edited", trials[0].name).mkdir(parents=True)
    with pytest.raises(ConfigError, match=r"^x: cannot resume: .*sweep\.json is gone"):
        check_same_trials(info, None, trials, "x", runs, resume=True)
    # nor afresh: what the started trials ran with cannot be checked, and rows would mix
    with pytest.raises(ConfigError, match=r"^x: cannot start afresh beside the trials started "
                                          r"in .*: .*sweep\.json is gone, so their settings "
                                          r"cannot be checked; --resume to continue them, or move"):
        check_same_trials(info, None, trials, "x", runs)
    with pytest.raises(ConfigError, match=r"sweep\.json records no settings this mtbrl compares"):
        check_same_trials(info, {"format": 1}, trials, "x", runs)
    assert "sweep.json is gone, so their settings cannot be checked" in refused(sweep, tmp_path / "ws")
    line = refused(sweep, tmp_path / "ws", "--resume")
    assert f"cannot resume: {info} is gone but trials have started in {runs}; restore it" in line
    assert line.endswith(f"or move {info.parent} and {runs} aside to start afresh"), line
    assert not info.exists() and not (tmp_path / "ws" / "runs" / "tune").exists()


def test_resume_refuses_a_drawn_entrys_changed_domain_once_a_drawn_trial_started(tmp_path):
    grid = {"method": {"grid_search": ["full"]}, "distill.margin": {"uniform": [0.5, 4.0]}}
    sweep = write_yaml(tmp_path / "drawn.yaml", {**TINY, "experiment": "drawn", "grid": grid,
                                                 "num_samples": 2})
    spec, root = load_sweep(sweep), tmp_path / "ws"
    info, runs = root / "results" / "drawn" / "sweep.json", trial_dir(root, "drawn")
    info.parent.mkdir(parents=True)
    write_record(info, sweep, root, str(root / "runs" / "tune"), spec.experiment, spec.trials(),
                 spec.sampled())
    record = json.loads(info.read_text())
    assert [c["sampled"] for c in record["configs"].values()] == [
        {"distill.margin": {"uniform": [0.5, 4.0]}}] * 2
    write_yaml(sweep, {**TINY, "experiment": "drawn", "num_samples": 2,
                       "grid": {**grid, "distill.margin": {"uniform": [0.5, 3.0]}}})
    moved = load_sweep(sweep)
    check_same_trials(info, record, moved.trials(), "x", runs, domains=moved.sampled())
    # a drawn trial's folder is named after its draw, not after the record's trial names
    (runs / f"{moved.trials()[0].name[:-len('-sample0')]}-3f2a9c1d04-sample0").mkdir(parents=True)
    with pytest.raises(ConfigError, match=r"settings changed: sampled\.distill\.margin\.uniform "
                                          r"\[0\.5, 4\.0\] -> \[0\.5, 3\.0\]\)"):
        check_same_trials(info, record, moved.trials(), "x", runs, True, moved.sampled())
    assert "sampled.distill.margin.uniform [0.5, 4.0] -> [0.5, 3.0]" in refused(sweep, root,
                                                                               "--resume")
    assert json.loads(info.read_text()) == record
    # a fresh start would draw afresh: new trials beside the drawn ones' rows
    with pytest.raises(ConfigError, match=r"cannot start afresh beside the drawn trials started in "
                                          r".*: Tune would draw distill\.margin afresh"):
        check_same_trials(info, record, spec.trials(), "x", runs, domains=spec.sampled())
    check_same_trials(info, record, spec.trials(), "x", runs, resume=True, domains=spec.sampled())
    # a record from before the domains (configs_format 1) is compared without them
    older = {**record, "configs_format": 1, "configs": {
        name: {k: v for k, v in c.items() if k != "sampled"} for name, c in record["configs"].items()}}
    check_same_trials(info, older, moved.trials(), "x", runs, True, moved.sampled())
    write_yaml(sweep, {**TINY, "experiment": "drawn", "num_samples": 2, "grid": grid,
                       "set": {"distill.beta": 0.3}})
    with pytest.raises(ConfigError, match=r"settings changed: distill\.beta"):
        check_same_trials(info, older, load_sweep(sweep).trials(), "x", runs, True)


def test_rows_in_the_results_table_count_as_started_when_the_run_folders_are_gone(tmp_path):
    """A trial's rows stay in results/<experiment>/metrics.parquet after runs/sweeps/<experiment>
    is deleted: a fresh start or resume under other settings would write beside them."""
    base, sweep, info = started(tmp_path)
    record, runs = json.loads(info.read_text()), trial_dir(tmp_path / "ws", "edited")
    table = info.parent / "metrics.parquet"
    write_yaml(base, {**TINY, "experiment": "base_run", "set": {"stage2.epochs": 5}})
    edited = load_sweep(sweep).trials()
    (table / next(iter(record["configs"]))).mkdir(parents=True)  # a trial's folder, no part
    check_same_trials(info, record, edited, "x", runs, table=table)  # no rows yet: nothing to mix
    (table / next(iter(record["configs"])) / "part-0-2.parquet").write_bytes(b"rows")
    assert not runs.exists()
    with pytest.raises(ConfigError, match=r"settings changed: stage2\.epochs 3 -> 5"):
        check_same_trials(info, record, edited, "x", runs, table=table)
    with pytest.raises(ConfigError, match=rf"cannot resume: .*sweep\.json is gone but trials have "
                                          rf"started in {table}; restore it"):
        check_same_trials(info, None, edited, "x", runs, resume=True, table=table)
    assert "settings changed: stage2.epochs 3 -> 5" in refused(sweep, tmp_path / "ws")
    assert "settings changed: stage2.epochs 3 -> 5" in refused(sweep, tmp_path / "ws", "--resume")
    assert not (tmp_path / "ws" / "runs").exists()


def test_the_record_keeps_the_mtbrl_that_started_the_trials(tmp_path):
    """Each start rewrites sweep.json ("mtbrl": the version that resolved its configs now); once
    trials have started, "started_by" stays the version of the start they go back to."""
    from mtbrl.pipeline.sweep import check_recorded
    from mtbrl.pipeline.sweep_record import mtbrl_version

    _, sweep, info = started(tmp_path)
    root, spec = tmp_path / "ws", load_sweep(sweep)
    first = json.loads(info.read_text())
    assert first["started_by"] == first["mtbrl"] == mtbrl_version()
    assert check_recorded(spec, root, spec.trials(), resume=True) is None  # nothing started
    trial_dir(root, "edited", spec.trials()[0].name).mkdir(parents=True)
    older = {**first, "mtbrl": "0.0.1 (1234567)"}  # started by an older mtbrl, before the key
    del older["started_by"]
    info.write_text(json.dumps(older))
    previous = check_recorded(spec, root, spec.trials(), resume=True)
    assert previous == older
    write_record(info, sweep, root, first["storage"], spec.experiment, spec.trials(), None, previous)
    again = json.loads(info.read_text())
    assert again["mtbrl"] == mtbrl_version() and again["started_by"] == "0.0.1 (1234567)"
    write_record(info, sweep, root, first["storage"], spec.experiment, spec.trials(), None, again)
    assert json.loads(info.read_text())["started_by"] == "0.0.1 (1234567)"
