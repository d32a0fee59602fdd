"""Sweeps through the real Ray Tune: validation before Ray starts, tables, resume after SIGKILL,
and a separately started `ray start --head` cluster on 127.0.0.1."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from mtbrl.errors import ConfigError
from mtbrl.pipeline.sweep import load_sweep
from mtbrl.pipeline.tune_job import TRIAL_STARTS

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(REPO), "TUNE_GLOBAL_CHECKPOINT_S": "0.5"}


def write_yaml(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


TINY = yaml.safe_load((REPO / "tune_configs" / "tiny.yaml").read_text())


@pytest.mark.parametrize("change,message", [
    ({"learning_rate": 0.1}, r"bad\.yaml: unknown key 'learning_rate'"),
    ({"grid": {"distill.margn": {"grid_search": [1.0]}}}, r"bad\.yaml: grid: unknown key 'distill\.margn'"),
    ({"grid": {"distill.margin": {"grid_search": ["wide"]}}}, r"bad\.yaml: grid: distill\.margin must be a number"),
    ({"grid": {"method": {"grid_search": ["full", "dqn"]}}}, r"bad\.yaml: grid: method must be one of"),
    ({"seeds": "three"}, r"bad\.yaml: 'seeds' must be a non-empty list of integers"),
    ({"grid": {"distill.next_state_threshold": {"grid_search": [0.2]}}},
     r"next_state_threshold is set but HalfCheetahVel's tasks differ only in reward"),
    ({"grid": {"distill.margin": {"between": [0, 1]}}}, r"grid\.distill\.margin must be a value or one of"),
])
def test_bad_sweep_files_are_one_clear_error(tmp_path, change, message):
    bad = write_yaml(tmp_path / "bad.yaml", {**TINY, **change})
    with pytest.raises(ConfigError, match=message):
        load_sweep(bad)


def test_bad_sweep_fails_before_ray_starts(tmp_path):
    bad = write_yaml(tmp_path / "bad.yaml", {**TINY, "grid": {"method": {"grid_search": ["dqn"]}}})
    out = subprocess.run([sys.executable, "-m", "mtbrl.cli", "sweep", str(bad), "--root", str(tmp_path)],
                         capture_output=True, text=True, env=ENV, timeout=120)
    assert out.returncode == 2
    assert "bad.yaml" in out.stderr and "method must be one of" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "Ray" not in out.stdout + out.stderr  # nothing started


def test_every_shipped_sweep_file_validates():
    names = {p.stem for p in (REPO / "tune_configs").glob("*.yaml")}
    assert {"main_comparison", "ablations", "triplet_margin", "thresholds", "reward_ensemble",
            "transfer", "quickstart", "tiny", "tiny_all"} <= names
    for path in (REPO / "tune_configs").glob("*.yaml"):
        spec = load_sweep(path)
        assert spec.trial_configs()
    assert len(load_sweep(REPO / "tune_configs" / "tiny.yaml").seeds) == 1
    assert load_sweep(REPO / "tune_configs" / "ablations.yaml").seeds == [0, 1, 2]


def test_grid_syntax_maps_onto_tune_search_spaces(tmp_path):
    from ray.tune.search.sample import Categorical, Float, LogUniform, Uniform

    from mtbrl.pipeline.sweep import tune_domain

    sweep = write_yaml(tmp_path / "sampled.yaml", {**TINY, "num_samples": 4, "grid": {
        "method": {"choice": ["full", "neither"]}, "distill.margin": {"uniform": [0.5, 4.0]},
        "distill.lr": {"loguniform": [1.0e-4, 1.0e-3]}, "distill.beta": 0.2}})
    spec = load_sweep(sweep)
    domains = {k: tune_domain(v) for k, v in spec.sampled().items()}
    assert set(domains) == {"method", "distill.margin", "distill.lr"}
    assert isinstance(domains["method"], Categorical) and domains["method"].categories == ["full", "neither"]
    margin, lr = domains["distill.margin"], domains["distill.lr"]
    assert isinstance(margin, Float) and isinstance(margin.get_sampler(), Uniform)
    assert (margin.lower, margin.upper) == (0.5, 4.0)
    assert isinstance(lr.get_sampler(), LogUniform) and (lr.lower, lr.upper) == (1.0e-4, 1.0e-3)
    assert tune_domain({"grid_search": [1, 2]}) == {"grid_search": [1, 2]}
    assert tune_domain(0.2) == 0.2
    assert all(c.distill.beta == 0.2 for c in spec.trial_configs())  # fixed values are overrides
    message = r"sampled\.yaml: grid\.distill\.margin\.uniform needs a list \[low, high\]"
    with pytest.raises(ConfigError, match=message):
        load_sweep(write_yaml(tmp_path / "sampled.yaml", {**TINY, "grid": {
            "distill.margin": {"uniform": [0.5]}}}))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_results_callback_unpickled_from_an_older_version_still_works(tmp_path):
    """Tune restores the pickled callback on resume; one pickled by an older mtbrl (no `show`,
    no `total`, a stale trials cache) gets the defaults and rereads trials.parquet."""
    import pickle

    from mtbrl.pipeline.tune_job import ResultsCallback

    callback = ResultsCallback(tmp_path, "old", show=False, total=4)
    callback.trials = {"stale": {}}
    for name in ("show", "total"):
        del callback.__dict__[name]
    restored = pickle.loads(pickle.dumps(callback))
    assert (restored.show, restored.total, restored.trials) == (True, None, None)
    assert restored.out == tmp_path and restored.experiment == "old"
    assert restored._load() == {}


def test_tiny_sweep_on_a_separately_started_cluster(tiny_data, tiny_teachers, tiny_root, tmp_path):
    port = _free_port()
    head = subprocess.Popen(["ray", "start", "--head", "--block", "--node-ip-address=127.0.0.1",
                             f"--port={port}", "--num-cpus=2", "--include-dashboard=false",
                             "--object-store-memory=268435456", "--disable-usage-stats"],
                            env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            executable=str(Path(sys.executable).parent / "ray"))
    try:
        out = subprocess.run([sys.executable, "-m", "mtbrl.cli", "sweep",
                              str(REPO / "tune_configs" / "tiny.yaml"), "--root", str(tiny_root),
                              "--address", f"127.0.0.1:{port}", "--storage", f"file://{tmp_path}/tune"],
                             capture_output=True, text=True, env=ENV, timeout=400)
        assert out.returncode == 0, out.stderr[-3000:]
    finally:
        head.send_signal(signal.SIGTERM)
        head.wait(timeout=60)
    results = tiny_root / "results" / "tiny"
    metrics = pq.read_table(results / "metrics.parquet").to_pandas()
    trials = pq.read_table(results / "trials.parquet").to_pandas()
    assert len(trials) == 4 and set(trials.status) == {"TERMINATED"}
    assert set(trials.method) == {"full", "neither"} and set(trials.epochs_done) == {2}
    # 4 trials x 2 epochs x 2 test tasks, no duplicates
    assert len(metrics) == 16 == len(metrics.drop_duplicates(["trial_id", "epoch", "task_index"]))
    assert {"experiment", "trial_id", "method", "margin", "epoch", "return", "episode_returns",
            "mean_return", "stage0_s", "stage1_s", "artifact_hashes"} <= set(metrics.columns)
    assert sorted(metrics.margin.unique()) == [0.0, 2.0]
    assert (trials.stage0_s > 0).all() and (trials.stage1_s > 0).all()


def test_sweep_killed_mid_run_resumes_without_redoing_finished_trials(
        ray_session, tiny_data, tiny_teachers, tiny_root, tmp_path):
    sweep = write_yaml(tmp_path / "resumable.yaml", {**TINY, "experiment": "resumable",
                                                    "set": {"stage2.epochs": 3,
                                                            "stage2.steps_per_epoch": 40}})
    address = ray_session.get_runtime_context().gcs_address
    command = [sys.executable, "-m", "mtbrl.cli", "sweep", str(sweep), "--root", str(tiny_root),
               "--address", address]
    proc = subprocess.Popen(command, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    table = tiny_root / "results" / "resumable" / "trials.parquet"
    finished_before: set[str] = set()
    deadline = time.time() + 300
    while time.time() < deadline:
        if table.exists():
            try:
                trials = pq.read_table(table).to_pylist()
            except Exception:  # noqa: BLE001 - being replaced
                continue
            done = {t["trial_id"] for t in trials if t["status"] == "TERMINATED"}
            if done:
                finished_before = done
                break
        time.sleep(0.2)
    time.sleep(1.0)  # let Tune snapshot the finished trial
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert finished_before, "a trial finished before the kill"
    trials = pq.read_table(table).to_pylist()
    assert any(t["status"] != "TERMINATED" for t in trials) or len(trials) < 4, \
        "at least one trial was unfinished at the kill"
    metrics_path = table.parent / "metrics.parquet"
    reported = {(r["trial_id"], r["epoch"], r["task_index"]): r["wall_s"]
                for r in pq.read_table(metrics_path).to_pylist()
                if r["trial_id"] not in finished_before}  # epochs of unfinished trials
    time.sleep(2)
    out = subprocess.run(command + ["--resume"], env=ENV, capture_output=True, text=True, timeout=400)
    assert out.returncode == 0, out.stderr[-3000:]
    # Tune's restored state may list a checkpoint the killed driver had already deleted: no
    # ERROR traceback for deleting it again
    assert "Traceback" not in out.stdout + out.stderr, out.stderr[-3000:]
    trials = pq.read_table(table).to_pandas()
    assert len(trials) == 4 and set(trials.status) == {"TERMINATED"}
    runs = tiny_root / "runs" / "sweeps" / "resumable"
    for name in finished_before:
        starts = (runs / name / TRIAL_STARTS).read_text().splitlines()
        assert len(starts) == 1, f"{name} finished before the kill and was not trained again"
    metrics = pq.read_table(tiny_root / "results" / "resumable" / "metrics.parquet").to_pandas()
    assert len(metrics) == len(metrics.drop_duplicates(["trial_id", "epoch", "task_index"]))
    after = {(r.trial_id, r.epoch, r.task_index): r.wall_s for r in metrics.itertuples()}
    last = {}
    for trial_id, epoch, _ in reported:
        last[trial_id] = max(epoch, last.get(trial_id, -1))
    kept = {k: v for k, v in reported.items() if k[1] < last[k[0]]}  # the last may be redone
    assert all(after[k] == v for k, v in kept.items()), \
        "unfinished trials continued from their last checkpoint: earlier epochs were not redone"
    assert len(metrics) == 4 * 3 * 2
    status = subprocess.run([sys.executable, "-m", "mtbrl.cli", "status", str(table.parent)],
                            env=ENV, capture_output=True, text=True, timeout=60)
    assert status.returncode == 0, status.stderr
    assert status.stdout.splitlines()[0] == "resumable: 4 trials — 4 terminated"
    assert sum(t in status.stdout for t in trials.trial_id) == 4  # every trial ranked (top 5)
    missing = subprocess.run([sys.executable, "-m", "mtbrl.cli", "status", str(tmp_path)],
                             env=ENV, capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2
    assert missing.stderr.strip() == (f"mtbrl: error: {tmp_path}/trials.parquet: no trials table; "
                                      f"is {tmp_path} the results folder of a sweep?")
