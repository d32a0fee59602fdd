"""Sweeps through the real Ray Tune: validation before Ray starts, one resolved config per
trial and its count, tables, failed trials, resume after SIGKILL, transfer trials sharing the
work their settings share, reservations, the Train-to-Tune bridge. (A separately started
two-node cluster: tests/test_cluster.py.)"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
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
TINY_ALL = {**TINY, "grid": {"method": {"grid_search": ["full", "neither", "contextual_bcq"]}}}
TINY_LR = load_sweep(REPO / "tune_configs" / "tiny.yaml").trials()[0].cfg.distill.lr


@pytest.mark.parametrize("change,message", [
    ({"learning_rate": 0.1}, r"bad\.yaml: unknown key 'learning_rate'"),
    ({"grid": {"distill.margn": {"grid_search": [1.0]}}}, r"bad\.yaml: grid: unknown key 'distill\.margn'"),
    ({"grid": {"distill.margin": {"grid_search": ["wide"]}}}, r"bad\.yaml: grid: distill\.margin must be a number"),
    ({"grid": {"method": {"grid_search": ["full", "dqn"]}}}, r"bad\.yaml: grid: method must be one of"),
    ({"seeds": "three"}, r"bad\.yaml: 'seeds' must be a non-empty list of integers"),
    ({"grid": {"distill.next_state_threshold": {"grid_search": [0.2]}}},
     r"next_state_threshold is set but HalfCheetahVel's tasks differ only in reward"),
    ({"grid": {"distill.margin": {"between": [0, 1]}}}, r"grid\.distill\.margin must be a value or one of"),
    ({"cpus_per_worker": 0}, r"bad\.yaml: 'cpus_per_worker' must be an integer >= 1 or a mapping"),
    ({"cpus_per_worker": {"cbcq": 2}}, r"bad\.yaml: cpus_per_worker: unknown method 'cbcq'"),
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
        assert spec.trials()
    assert len(load_sweep(REPO / "tune_configs" / "tiny.yaml").seeds) == 1
    assert load_sweep(REPO / "tune_configs" / "ablations.yaml").seeds == [0, 1, 2]


def test_grids_are_a_union_and_a_transfer_point_beside_its_stage2_point_keeps_both(tmp_path):
    """Names hash the point, not the kind: a transfer grid of the stage-2 grid's very point would
    otherwise take its trial's place; a point two grids of one kind give is one trial."""
    stage2, transfer = {"method": "full"}, {"kind": "transfer", "method": "full"}
    names = []
    for grids in ([stage2, transfer, stage2], [transfer, stage2]):
        spec = load_sweep(write_yaml(tmp_path / "both.yaml", {**TINY, "grid": None,
                                                              "grids": grids}))
        trials = spec.trials()
        assert [t.kind for t in trials] == ["stage2", "transfer"] and spec.n_trials == 2
        assert trials[1].name == f"{trials[0].name}-transfer"
        names.append([t.name for t in trials])
    assert names[0] == names[1]  # whichever grid comes first


def test_a_grid_value_written_another_way_keeps_its_trials_names(tmp_path):
    """2 for a float setting, '3e-4' for 3.0e-4: the same settings, so the same trials (a resume
    of the sweep finds them), and Tune's columns hold the resolved values."""
    trials = []
    for margins, lr in (([0.0, 2.0], 3.0e-4), ([0, 2], "3e-4")):
        trials.append(load_sweep(write_yaml(tmp_path / "spelt.yaml", {**TINY, "grid": {
            "distill.margin": {"grid_search": margins}, "distill.lr": lr}})).trials())
    assert [t.name for t in trials[0]] == [t.name for t in trials[1]]
    assert [t.params["distill.margin"] for t in trials[1]] == [0.0, 2.0]
    assert isinstance(trials[1][1].params["distill.margin"], float)
    assert trials[1][0].params["distill.lr"] == 3.0e-4
    # a point's values are the grid's, not what the sweep-level placement makes of them
    placed = load_sweep(write_yaml(tmp_path / "placed.yaml", {**TINY, "cpus_per_worker": 2,
                                                              "grid": {"stage2.cpus_per_worker": {
                                                                  "grid_search": [1, 2]}}})).trials()
    assert [t.params["stage2.cpus_per_worker"] for t in placed] == [1, 2]


def test_grid_syntax_maps_onto_tune_search_spaces(tmp_path):
    from ray.tune.search.sample import Categorical, Float, LogUniform, Uniform

    from mtbrl.pipeline.tune_job import tune_domain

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
    assert all(t.cfg.distill.beta == 0.2 for t in spec.trials())  # fixed values are overrides
    message = r"sampled\.yaml: grid\.distill\.margin\.uniform needs a list \[low, high\]"
    with pytest.raises(ConfigError, match=message):
        load_sweep(write_yaml(tmp_path / "sampled.yaml", {**TINY, "grid": {
            "distill.margin": {"uniform": [0.5]}}}))


def test_trials_are_resolved_once_and_counted_with_num_samples(tmp_path):
    """num_samples repeats every grid point (Tune draws the sampled entries afresh for each);
    the count is points x samples, each a distinct trial, not the ends of the ranges."""
    sweep = write_yaml(tmp_path / "sampled.yaml", {**TINY, "num_samples": 3, "seeds": [0, 1], "grid": {
        "method": {"grid_search": ["full", "neither"]}, "distill.margin": {"uniform": [0.5, 4.0]}}})
    spec = load_sweep(sweep)
    trials = spec.trials()
    assert len(trials) == 2 * 2 * 3 and len({t.name for t in trials}) == 12
    assert all(t.sampled == ("distill.margin",) for t in trials)
    drawn = trials[0].draw({"distill.margin": 1.25})
    assert drawn.cfg.distill.margin == 1.25 and drawn.params["distill.margin"] == 1.25
    assert drawn.name == trials[0].drawn({"distill.margin": 1.25})[0] != trials[0].name
    assert spec.settings() == ("distill.margin", "method")


def test_results_callback_pickled_by_tune_rereads_the_trials_table(tmp_path):
    """Tune pickles the callback with the experiment and restores it on resume: its trials
    cache is not pickled, so the restored one reads trials.parquet afresh."""
    import pickle

    from mtbrl.pipeline.trials import Plan
    from mtbrl.pipeline.tune_job import ResultsCallback

    callback = ResultsCallback(tmp_path, Plan("old", str(tmp_path), str(tmp_path / "m"), {}),
                               show=False)
    callback.trials = {"stale": {}}
    restored = pickle.loads(pickle.dumps(callback))
    assert restored.trials is None and restored.out == tmp_path
    assert restored._load() == {}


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


@pytest.mark.timeout(2400)
def test_failed_trial_makes_the_sweep_fail_naming_it_and_rows_stay_out_of_tune_logs(
        ray_session, tiny_data, tiny_teachers, tiny_root, tmp_path):
    """Two grids (a parameter column that one of them does not set); one trial fails while it
    trains (a learning rate that passes validation and diverges to NaN in its first epoch). The
    sweep finishes the other, then exits 2 naming the failed trial and
    its error line. Rows are Parquet parts; Tune's own logs carry only scalars, and Tune's
    config has one entry per swept dotted key."""
    sweep = write_yaml(tmp_path / "failing.yaml", {
        **{k: v for k, v in TINY.items() if k != "grid"}, "experiment": "failing",
        "grids": [{"method": "full"},
                  {"method": "neither", "distill.lr": 1.0e+30}]})
    address = ray_session.get_runtime_context().gcs_address
    out = subprocess.run([sys.executable, "-m", "mtbrl.cli", "sweep", str(sweep), "--root",
                          str(tiny_root), "--address", address, "--storage", f"{tmp_path}/tune"],
                         capture_output=True, text=True, env=ENV, timeout=1200)
    assert out.returncode == 2, out.stdout[-2000:] + out.stderr[-3000:]
    failed = load_sweep(sweep).trials()[1].name
    assert f"sweep failing: 1 of 2 trials failed" in out.stderr
    assert f"{failed}: TrainingError: NaN in " in out.stderr, out.stderr[-3000:]
    results = tiny_root / "results" / "failing"
    metrics = pd.read_parquet(results / "metrics.parquet")
    assert set(metrics.trial_id) == {load_sweep(sweep).trials()[0].name} and len(metrics) == 4
    assert set(metrics["distill.lr"]) == {TINY_LR}  # the preset's: its grid sets none
    trials = pq.read_table(results / "trials.parquet").to_pandas()
    assert dict(zip(trials.trial_id, trials.status))[failed] == "ERROR"
    assert "best_return" not in trials.columns and trials["smoothed_return"].notna().sum() == 1
    logs = list((tmp_path / "tune" / "failing").glob("*/result.json"))
    assert logs
    for log in logs:
        for line in log.read_text().splitlines():
            result = json.loads(line)
            assert "rows_json" not in result and len(line) < 4000
            assert {"distill.margin", "method", "distill.lr"} & set(result["config"])


@pytest.mark.timeout(2400)
def test_transfer_trials_share_the_policy_and_the_curves_their_settings_share(
        ray_session, tiny_data, tiny_teachers, tiny_root, tmp_path):
    """Two smoothing rates: one trained full model per (distribution, seed), SAC from scratch
    (which no rate changes) run once, the rate-dependent methods once per rate; each trial's
    final return per transfer method, none averaged over methods. A workspace of its own with
    the session's stages 0-1 copied in: the counts below are this sweep's alone (the notebook
    tests' tiny_all sweep trains transfer policies and curves in the shared workspace)."""
    shared, tiny_root = tiny_root, tmp_path / "workspace"
    shutil.copytree(shared / "data", tiny_root / "data")
    shutil.copytree(shared / "artifacts", tiny_root / "artifacts",
                    ignore=shutil.ignore_patterns("transfer_curve"))
    sweep = write_yaml(tmp_path / "rates.yaml", {
        **{k: v for k, v in TINY.items() if k != "grid"}, "experiment": "rates", "kind": "transfer",
        "grid": {"method": "full", "transfer.sac.policy_target_rate": {"grid_search": [0.1, 0.5]}}})
    address = ray_session.get_runtime_context().gcs_address
    out = subprocess.run([sys.executable, "-m", "mtbrl.cli", "sweep", str(sweep), "--root",
                          str(tiny_root), "--address", address, "--storage", f"{tmp_path}/tune"],
                         capture_output=True, text=True, env=ENV, timeout=1200)
    assert out.returncode == 0, out.stderr[-3000:]
    policies = [p for p in (tiny_root / "runs").rglob("policy.pt")
                if "rates" in str(p) or "policies" in str(p)]
    assert len(policies) == 1, policies
    curves = list((tiny_root / "artifacts" / "transfer_curve").glob("*/model.pt"))
    assert len(curves) == 5  # 1 task: sac_scratch once, mbml_init and sac_variant per rate
    metrics = pd.read_parquet(tiny_root / "results" / "rates" / "metrics.parquet")
    scratch = metrics[metrics.method == "sac_scratch"].sort_values(["trial_id", "env_steps"])
    a, b = (g["return"].tolist() for _, g in scratch.groupby("trial_id"))
    assert a == b
    trials = pq.read_table(tiny_root / "results" / "rates" / "trials.parquet").to_pandas()
    assert trials["final_return"].isna().all()
    for _, t in trials.iterrows():
        final = json.loads(t.final_returns)
        assert set(final) == {"mbml_init", "sac_scratch", "sac_variant"}
        mine = metrics[metrics.trial_id == t.trial_id]
        for method, value in final.items():
            rows = mine[mine.method == method]
            assert value == pytest.approx(rows[rows.env_steps == rows.env_steps.max()]["return"].mean())


def test_a_transfer_trial_reuses_the_policy_a_stage2_trial_trained(tmp_path):
    """The full model a transfer trial needs is found among the workspace's finished stage-2 runs
    by its stage-2 settings (seed included), not by folder name; unfinished runs and other
    settings are passed over, and the copy says where it came from."""
    import torch

    from mtbrl.config import dump_yaml, load_preset
    from mtbrl.pipeline.results import STAGE2_SECTIONS
    from mtbrl.pipeline.tune_job import copy_policy, finished_policy

    cfg = load_preset("tiny", "HalfCheetahVel")
    key = cfg.section_hash(*STAGE2_SECTIONS)

    def run(folder: str, config, finished: bool = True) -> Path:
        path = tmp_path / "runs" / folder
        path.mkdir(parents=True)
        (path / "config.yaml").write_text(dump_yaml(config))
        if finished:
            torch.save({"weights": torch.arange(3.0)}, path / "policy.pt")
        return path

    assert finished_policy(tmp_path, key) is None
    run("sweeps/a/HalfCheetahVel-full-seed0-unfinished", cfg, finished=False)
    run("sweeps/a/HalfCheetahVel-full-seed0-other", cfg.replace({"seed": 1}))
    run("sweeps/a/HalfCheetahVel-full-seed0-lr", cfg.replace({"distill.lr": 1e-2}))
    assert finished_policy(tmp_path, key) is None
    stale = run("sweeps/a/HalfCheetahVel-full-seed0-restarted", cfg)  # training again
    os.utime(stale / "policy.pt", (1e9, 1e9))
    assert finished_policy(tmp_path, key) is None
    done = run("sweeps/b/any-name", cfg)
    assert finished_policy(tmp_path, key) == done
    copy_policy(done, tmp_path / "runs" / "policies" / "p")
    copied = tmp_path / "runs" / "policies" / "p"
    assert torch.load(copied / "policy.pt")["weights"].tolist() == [0.0, 1.0, 2.0]
    assert (copied / "source.txt").read_text().strip() == str(done)


def test_trials_reserve_their_child_tasks_through_a_placement_group_factory(tmp_path):
    """A trial's bundle plus children_per_trial 1-CPU bundles; evaluation and transfer tasks
    take 1 CPU each, so they run in those bundles, never at 0 CPUs beside the reservation."""
    from mtbrl.pipeline.stage2 import _evaluate_remote
    from mtbrl.pipeline.transfer_job import _transfer_remote
    from mtbrl.pipeline.trials import Plan
    from mtbrl.pipeline.tune_job import reservation

    sweep = write_yaml(tmp_path / "kids.yaml", {**TINY, "children_per_trial": 3})
    spec = load_sweep(sweep)
    assert spec.children_per_trial == 3
    plan = Plan("kids", str(tmp_path), str(tmp_path / "m"), {}, children=spec.children_per_trial)
    pgf = reservation(plan)
    assert pgf.bundles == [{"CPU": 1.0}] * 4 and pgf.required_resources == {"CPU": 4.0}
    train = reservation(Plan("kids", str(tmp_path), str(tmp_path / "m"), {}, in_process=False,
                             children=2))
    assert train.head_bundle_is_empty and train.bundles == [{"CPU": 1.0}] * 2
    assert _evaluate_remote._default_options["num_cpus"] == 1
    assert _transfer_remote._default_options["num_cpus"] == 1
    with pytest.raises(ConfigError, match=r"kids\.yaml: 'children_per_trial' must be at least 0"):
        load_sweep(write_yaml(tmp_path / "kids.yaml", {**TINY, "children_per_trial": -1}))
    # none: an in-process trial holds its own CPU only and evaluates in its own process
    alone = load_sweep(write_yaml(tmp_path / "kids.yaml", {**TINY, "children_per_trial": 0}))
    pgf = reservation(Plan("kids", str(tmp_path), str(tmp_path / "m"), {},
                           children=alone.children_per_trial))
    assert pgf.bundles == [{"CPU": 1.0}] and pgf.required_resources == {"CPU": 1.0}
    # cpus_per_worker per method: that method's trials hold (and train on) more, the others
    # keep their preset's, and no trial's name or params change
    from mtbrl.pipeline.trials import TRIAL_KEY
    from mtbrl.pipeline.tune_job import TrialResources

    plain = {t.name: t for t in load_sweep(write_yaml(tmp_path / "p.yaml", TINY_ALL)).trials()}
    spec = load_sweep(write_yaml(tmp_path / "c.yaml", {**TINY_ALL, "children_per_trial": 0,
                                                        "cpus_per_worker": {"neither": 2}}))
    trials = {t.name: t for t in spec.trials()}
    assert trials.keys() == plain.keys()
    assert all(t.params == plain[t.name].params for t in trials.values())
    cpus = {t.cfg.method: t.cfg.stage2.cpus_per_worker for t in trials.values()}
    assert cpus["neither"] == 2 and cpus["full"] == 1 == cpus["contextual_bcq"]
    resources = TrialResources(Plan("c", str(tmp_path), str(tmp_path / "m"), trials, children=0))
    heads = {t.cfg.method: resources({TRIAL_KEY: n}).bundles for n, t in trials.items()}
    assert heads["neither"] == [{"CPU": 2.0}] and heads["full"] == [{"CPU": 1.0}]
    assert resources.held() == [1.0, 2.0]
    every = load_sweep(write_yaml(tmp_path / "e.yaml", {**TINY_ALL, "cpus_per_worker": 3}))
    assert {t.cfg.stage2.cpus_per_worker for t in every.trials()} == {3}
    for other in ({"workers_per_trial": 2}, {"in_process": False}, {"kind": "transfer"}):
        with pytest.raises(ConfigError, match=r"kids\.yaml: 'children_per_trial: 0' .* "
                                              r"needs stage-2 trials that run in-process"):
            load_sweep(write_yaml(tmp_path / "kids.yaml",
                                  {**TINY, "children_per_trial": 0, **other}))


@pytest.mark.timeout(2400)
def test_a_trial_with_a_torch_trainer_reports_to_tune_through_rays_bridge(
        ray_session, tiny_data, tiny_teachers, tiny_root, tmp_path):
    """in_process: false runs the trial's stage 2 as a TorchTrainer; its epochs reach Tune
    through ray.tune.integration.ray_train (which adds the Train checkpoint's path), not
    through a thread polling the results file."""
    sweep = write_yaml(tmp_path / "bridge.yaml", {
        **{k: v for k, v in TINY.items() if k != "grid"}, "experiment": "bridge",
        "in_process": False, "workers_per_trial": 1, "grid": {"method": "full"}})
    address = ray_session.get_runtime_context().gcs_address
    out = subprocess.run([sys.executable, "-m", "mtbrl.cli", "sweep", str(sweep), "--root",
                          str(tiny_root), "--address", address, "--storage", f"{tmp_path}/tune"],
                         capture_output=True, text=True, env=ENV, timeout=1200)
    assert out.returncode == 0, out.stderr[-3000:]
    logs = list((tmp_path / "tune" / "bridge").glob("*/result.json"))
    assert len(logs) == 1
    reports = [json.loads(line) for line in logs[0].read_text().splitlines()]
    assert [r["epoch"] for r in reports] == [0, 1]
    assert all("checkpoint_path" in r for r in reports)
    # epoch 0's evaluation ran while epoch 1 trained; the last report carries the final one
    assert reports[-1]["evaluated_epoch"] == 1 and reports[-1]["mean_return"] is not None
    metrics = pd.read_parquet(tiny_root / "results" / "bridge" / "metrics.parquet")
    assert sorted(metrics.epoch) == [0, 0, 1, 1]
    trials = pq.read_table(tiny_root / "results" / "bridge" / "trials.parquet").to_pylist()
    assert trials[0]["status"] == "TERMINATED" and trials[0]["epochs_done"] == 2


@pytest.mark.parametrize("children,expected", [(0, {"cpus": None}), (1, None)])
def test_an_in_process_trial_evaluates_itself_only_without_child_bundles(
        monkeypatch, tmp_path, children, expected):
    """children_per_trial 0: the trial's stage-2 loop evaluates in its own process (cpus None);
    with child bundles it keeps the default, 1-CPU evaluation tasks placed in them."""
    from mtbrl.pipeline import stages, train_job, tune_job
    from mtbrl.pipeline.trials import TRIAL_KEY, Plan

    seen, makes = [], []
    monkeypatch.setattr(stages, "ensure_stages",
                        lambda cfg, root, show=True, make=True: makes.append(make))
    monkeypatch.setattr(train_job, "stage2_config",
                        lambda *args, children=None, **kwargs: seen.append(children) or {})
    monkeypatch.setattr(train_job, "stage2_loop", lambda config, session: None)
    trial = load_sweep(REPO / "tune_configs" / "tiny.yaml").trials()[0]
    plan = Plan("kids", str(tmp_path), str(tmp_path / "m"), {trial.name: trial}, children=children)
    tune_job.trial_fn({TRIAL_KEY: trial.name}, plan)
    assert seen == [expected]
    # without child bundles it holds every CPU stage 0-1's tasks could use: it only finds them
    assert makes == [bool(children)]


def test_stages_that_may_not_be_made_are_an_error_naming_what_is_missing(
        ray_session, tiny_cfg, tiny_data, tiny_teachers, tiny_root, tmp_path):
    from mtbrl.errors import ArtifactError
    from mtbrl.pipeline.stages import ensure_stages

    with pytest.raises(ArtifactError, match=r"no valid stage-0 data for training tasks \[0, 1\]"):
        ensure_stages(tiny_cfg, tmp_path, show=False, make=False)
    # the shared tiny workspace: its data is there, teachers of other settings are not
    other = tiny_cfg.replace({"teachers.bcq.steps": tiny_cfg.teachers.bcq.steps + 1})
    with pytest.raises(ArtifactError, match=r"artifacts: no stage-1 teachers of training tasks"):
        ensure_stages(other, tiny_root, show=False, make=False)
    found = ensure_stages(tiny_cfg, tiny_root, show=False, make=False)
    assert found.data_dir == tiny_data[0] and len(found.teachers) == len(tiny_teachers)
