"""The command line under a hostile but fair user (issue 19): Ctrl-C, two drivers on one
experiment, broken or foreign task files, full or refusing storage, out-of-range settings,
batched caches, file modes, stray log files. Each test drives the real code: the `mtbrl`
command in a subprocess where the behaviour is the command's, real Ray, real files."""

from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
import yaml

from mtbrl.config import PRESETS, load_preset, load_yaml
from mtbrl.errors import ConfigError, DataError

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(REPO), "TUNE_GLOBAL_CHECKPOINT_S": "0.5"}
TINY = yaml.safe_load((REPO / "tune_configs" / "tiny.yaml").read_text())
DISTRIBUTIONS = ("HalfCheetahVel", "AntDir", "AntGoal", "HumanoidDir", "WalkerParam", "UmazeGoal-M")


def mtbrl(*args: str, timeout: float = 120, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mtbrl.cli", *args], capture_output=True,
                          text=True, env=ENV, timeout=timeout, **kwargs)


def error_lines(out: subprocess.CompletedProcess) -> list[str]:
    """stderr without Ray's start-up lines."""
    return [line for line in out.stderr.splitlines() if line.strip()
            and " INFO " not in line and "Started a local Ray" not in line]


def write_yaml(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


def results_rows(methods: tuple[str, ...]) -> list[dict]:
    """Stage-2 result rows of `methods` on HalfCheetahVel: 2 seeds x 3 epochs x 2 test tasks."""
    return [{"experiment": "hand", "trial_id": f"{m}-seed{s}", "kind": "stage2", "method": m,
             "ablation": "none", "distribution": "HalfCheetahVel", "preset": "tiny", "seed": s,
             "data_seed": 0, "margin": 2.0, "reward_members": 4, "policy_target_rate": 0.1,
             "params": json.dumps({"distribution": "HalfCheetahVel", "seed": s, "data_seed": 0,
                                   "method": m}),
             "epoch": e, "gradient_steps": 100 * (e + 1), "split": "test", "task_index": t,
             "return": float(s + e + t), "episode_returns": [0.0, 0.0, 1.0, 1.0, 1.0]}
            for m in methods for s in (0, 1) for e in range(3) for t in range(2)]


def interruptible() -> None:
    """A child's Ctrl-C as a terminal gives it: a shell that starts the suite in the background
    hands its children SIGINT ignored, and Python then never raises KeyboardInterrupt."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_for(predicate, timeout: float, what: str) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return
        time.sleep(0.2)
    pytest.fail(f"timed out waiting for {what}")


# --- item 5: ranges, YAML syntax, unknown keys; before Ray starts -------------------------

PROBED = [("stage2.epochs", -1, "stage2.epochs must be an integer >= 1"),
          ("distill.margin", float("inf"), "distill.margin must be a finite number >= 0"),
          ("n_train_tasks", 0, "n_train_tasks must be an integer >= 1"),
          ("n_train_tasks", -1, "n_train_tasks must be an integer >= 1"),
          ("n_train_tasks", 11,
           r"n_train_tasks must be in 1\.\.10 \(HalfCheetahVel has 10 training tasks\)"),
          ("distill.batch_size", 0, "distill.batch_size must be an integer >= 1"),
          ("distill.lr", -1.0, "distill.lr must be a finite number > 0"),
          ("collect.interactions", 0, "collect.interactions must be an integer >= 1"),
          ("collect.sac.gamma", 1.5, r"collect.sac.gamma must be a finite number in \[0, 1\)"),
          ("distill.q_hidden", [64, 0], "every entry of distill.q_hidden must be an integer >= 1")]


@pytest.mark.parametrize("key,value,message", PROBED)
def test_out_of_range_settings_are_refused_when_the_config_is_built(key, value, message):
    cfg = load_preset("tiny", "HalfCheetahVel")
    with pytest.raises(ConfigError, match=f"--set: {message}, got"):
        cfg.replace({key: value}, where="--set")


def test_every_numeric_setting_of_every_preset_has_a_range():
    from mtbrl.config import numeric_settings, range_of

    for preset in PRESETS:
        for name in DISTRIBUTIONS:
            settings = numeric_settings(load_preset(preset, name))
            assert settings, "the walk finds the settings"
            assert [k for k, _ in settings if range_of(k) is None] == []


def test_out_of_range_set_on_the_command_line_fails_before_anything_runs(tmp_path):
    out = mtbrl("distill", "--preset", "tiny", "--root", str(tmp_path), "--set", "stage2.epochs=-1")
    assert out.returncode == 2
    assert out.stderr.strip() == ("mtbrl: error: --set: stage2.epochs must be an integer >= 1, "
                                  "got -1")
    assert list(tmp_path.iterdir()) == [], "nothing collected, trained or written"


def test_yaml_syntax_errors_give_line_and_column_and_unknown_keys_list_the_valid_ones(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("experiment: x\ndistributions: [HalfCheetahVel\npreset: tiny\n")
    out = mtbrl("sweep", str(bad), "--root", str(tmp_path))
    assert out.returncode == 2 and len(error_lines(out)) == 1
    assert f"{bad}: not valid YAML at line 3, column 7" in out.stderr
    config = tmp_path / "config.yaml"
    config.write_text("distribution: HalfCheetahVel\nstage2: {epochs: 2\n")
    with pytest.raises(ConfigError, match=r"config\.yaml: not valid YAML at line 3, column 1"):
        load_yaml(config)
    out = mtbrl("distill", "--preset", "tiny", "--set", "distill.marign=1", "--root", str(tmp_path))
    assert out.returncode == 2
    assert "unknown key 'distill.marign'; distill has: batch_size, beta," in out.stderr
    assert "margin" in out.stderr


def test_sweep_bounds_and_experiment_names_are_checked(tmp_path):
    from mtbrl.pipeline.sweep import load_sweep

    log = write_yaml(tmp_path / "log.yaml", {**TINY, "grid": {"distill.lr": {"loguniform": [0, 1e-3]}}})
    with pytest.raises(ConfigError, match=r"grid\.distill\.lr\.loguniform needs numbers \[low, "
                                          r"high\] with 0 < low < high, got \[0, 0\.001\]"):
        load_sweep(log)
    outside = write_yaml(tmp_path / "outside.yaml", {**TINY, "experiment": "../../x"})
    out = mtbrl("sweep", str(outside), "--root", str(tmp_path / "root"))
    assert out.returncode == 2 and len(error_lines(out)) == 1
    assert "'experiment' must be one folder name" in out.stderr
    assert not (tmp_path / "x").exists() and not (tmp_path / "root").exists()


# --- item 4: one line, not a traceback ----------------------------------------------------

def test_evaluate_on_a_folder_that_is_not_a_run_is_one_line(tmp_path):
    out = mtbrl("evaluate", str(tmp_path))
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip() == (f"mtbrl: error: {tmp_path}: not a finished run folder (no "
                                  "config.yaml or policy.pt); give one of runs/<distribution>/<run> "
                                  "that `mtbrl distill` finished")


def test_evaluate_with_no_draws_is_one_line(tmp_path):
    out = mtbrl("evaluate", str(tmp_path), "--draws", "0")
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip() == ("mtbrl: error: --draws: expected a positive number of protocol "
                                  "draws, got 0")


def test_protocol_draws_never_share_an_episode_seed_and_are_capped():
    from mtbrl.errors import ConfigError
    from mtbrl.pipeline.stage2 import TASK_SEED_STRIDE, draw_seeds

    seeds = draw_seeds(39, 200, 5)  # as many as fit below the next task's seeds
    assert seeds[:3] == [39, 44, 49] and seeds[-1] + 5 == 39 + TASK_SEED_STRIDE
    with pytest.raises(ConfigError, match=r"^--draws: at most 200 draws of 5 episodes, got 201$"):
        draw_seeds(39, 201, 5)


def _limit_file_size() -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, (64, 64))


def test_a_write_the_storage_refuses_is_one_line_naming_the_file(tmp_path):
    out = subprocess.run([sys.executable, "-m", "mtbrl.cli", "sweep",
                          str(REPO / "tune_configs" / "tiny.yaml"), "--root", str(tmp_path)],
                         capture_output=True, text=True, env=ENV, timeout=120,
                         preexec_fn=_limit_file_size)
    assert out.returncode == 2, out.stderr[-2000:]
    assert out.stderr.strip() == (f"mtbrl: error: {tmp_path}/results/tiny/sweep.json: cannot "
                                  "write (File too large)")
    assert not list((tmp_path / "results" / "tiny").glob("*.tmp")), "no temporary file left"


def test_a_full_disk_is_one_line_naming_the_file(tmp_path):
    """ENOSPC on a real 16 KiB tmpfs, mounted in a user+mount namespace (`unshare -rm`)."""
    from mtbrl.pipeline.results import to_table, write_table

    if shutil.which("unshare") is None:
        pytest.skip("no unshare(1) to mount a small file system")
    results, full = tmp_path / "results", tmp_path / "full"
    full.mkdir()
    write_table(results / "metrics.parquet", to_table(results_rows(("full", "contextual_bcq", "pearl"))))
    probe = subprocess.run(["unshare", "-rm", "sh", "-c", f"mount -t tmpfs -o size=16k tmpfs {full}"],
                           capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs in a user namespace here: {probe.stderr.strip()}")
    command = (f"mount -t tmpfs -o size=16k tmpfs {full} && exec {sys.executable} -m mtbrl.cli "
               f"plot {results} --figure main_comparison --out {full}")
    out = subprocess.run(["unshare", "-rm", "sh", "-c", command], capture_output=True, text=True,
                         env=ENV, timeout=300)
    assert out.returncode == 2, out.stderr[-2000:]
    assert out.stderr.strip() == (f"mtbrl: error: {full}/main_comparison.png: cannot write "
                                  "(No space left on device)")


def test_an_error_inside_a_ray_task_is_reported_as_its_own_line(ray_session):
    from mtbrl.cli import _user_error

    @ray_session.remote
    def read_broken(path):
        from mtbrl.data import read_task_batch

        return read_task_batch(path)

    with pytest.raises(Exception) as err:
        ray_session.get(read_broken.remote("/nonexistent/task_00.parquet"))
    assert len(str(err.value).splitlines()) > 2  # Ray's message carries the remote frames
    assert _user_error(err.value) == "/nonexistent/task_00.parquet: task batch file does not exist"


# --- item 3: task files ---------------------------------------------------------------------

def batch(n=40, task_index=0):
    rng = np.random.default_rng(task_index)
    return {"task_index": np.full(n, task_index, np.int32), "episode": np.zeros(n, np.int32),
            "step": np.arange(n, dtype=np.int32), "obs": rng.normal(size=(n, 20)),
            "action": rng.uniform(-1, 1, (n, 6)), "reward": rng.normal(size=n),
            "next_obs": rng.normal(size=(n, 20)), "terminal": np.zeros(n, bool),
            "truncated": np.zeros(n, bool)}


def test_zero_rows_and_nan_rewards_are_refused_naming_the_file(tmp_path):
    from mtbrl.data import read_task_batch, write_task_batch

    meta = {"distribution": "HalfCheetahVel", "task_index": 0, "task": 0.5}
    with pytest.raises(DataError, match=r"empty\.parquet: holds no transitions \(0 rows\)"):
        write_task_batch(tmp_path / "empty.parquet", batch(0), meta)
    nan = batch()
    nan["reward"][[3, 7]] = np.nan
    with pytest.raises(DataError, match=r"nan\.parquet: column 'reward' has NaN or infinite "
                                        r"values in 2 rows \(first: row 3\)"):
        write_task_batch(tmp_path / "nan.parquet", nan, meta)
    assert not list(tmp_path.iterdir()), "nothing written"
    # a file that got its NaN (or lost its rows) some other way is refused when read
    path = tmp_path / "task_00.parquet"
    write_task_batch(path, batch(), meta)
    table = pq.read_table(path)
    rewards = table.column("reward").to_numpy().copy()
    rewards[5] = np.inf
    pq.write_table(table.set_column(table.schema.get_field_index("reward"), "reward",
                                    [rewards.astype(np.float32)]).replace_schema_metadata(
        table.schema.metadata), path)
    with pytest.raises(DataError, match=r"task_00\.parquet: column 'reward' has NaN or infinite "
                                        r"values in 1 rows \(first: row 5\)"):
        read_task_batch(path, "HalfCheetahVel")
    pq.write_table(table.slice(0, 0), path)
    meta0 = json.loads(pq.read_schema(path).metadata[b"mtbrl.task_batch"])
    assert meta0["n_transitions"] == 40  # the footer says 40, the rows are gone
    table = pq.read_table(path)
    raw = json.dumps({**meta0, "n_transitions": 0}).encode()
    pq.write_table(table.replace_schema_metadata({b"mtbrl.task_batch": raw}), path)
    with pytest.raises(DataError, match=r"task_00\.parquet: holds no transitions"):
        read_task_batch(path, "HalfCheetahVel")


def test_a_file_in_another_tasks_slot_is_refused(tmp_path):
    from mtbrl.data import read_task_batch, write_task_batch

    path = tmp_path / "task_00.parquet"
    write_task_batch(path, batch(task_index=1), {"distribution": "HalfCheetahVel", "task_index": 1,
                                                 "task": 1.5})
    with pytest.raises(DataError, match=r"task_00\.parquet: holds task 1 \(1\.5\), expected task 0 "
                                        r"\(0\.5\)"):
        read_task_batch(path, "HalfCheetahVel", task_index=0, task=0.5)
    read_task_batch(path, "HalfCheetahVel", task_index=1, task=1.5)


# --- items 3 and 6: a collection in batched groups ------------------------------------------

@pytest.fixture(scope="module")
def batched(ray_session, tmp_path_factory):
    """Tiny collection with 2 tasks per worker (one batched SAC for tasks 0 and 1)."""
    from mtbrl.pipeline.collect import run_collection

    cfg = load_preset("tiny", "HalfCheetahVel").replace(
        {"collect.tasks_per_worker": 2, "teachers.tasks_per_worker": 2})
    root = tmp_path_factory.mktemp("batched")
    run_collection(cfg, root / "A", show=False)
    return cfg, root


def sha(path: Path) -> str:
    from mtbrl.data import read_metadata

    return read_metadata(path)["content_sha256"]


@pytest.mark.timeout(900)  # two collections
def test_a_task_recollected_after_a_crash_is_the_batched_result(batched, capsys):
    from mtbrl.pipeline.collect import run_collection, task_file

    cfg, root = batched
    a, b = root / "A", root / "B"
    shutil.copytree(a, b)
    task_file(b, 1).unlink()  # lost in a crash
    summaries = run_collection(cfg, b)
    assert sha(task_file(b, 1)) == sha(task_file(a, 1)), "one content per folder and file name"
    assert sha(task_file(b, 0)) == sha(task_file(a, 0))
    assert [s.get("skipped", False) for s in summaries] == [False, False]  # the group, again
    capsys.readouterr()
    # a file copied into another task's slot: named, replaced with what belongs there
    shutil.copy(task_file(b, 1), task_file(b, 0))
    run_collection(cfg, b)
    out = capsys.readouterr().out
    assert f"replacing {task_file(b, 0)}: holds task 1" in out
    assert "expected task 0" in out and "(1 new" not in out
    assert sha(task_file(b, 0)) == sha(task_file(a, 0))


def test_a_teacher_retrained_after_a_crash_is_the_batched_one(batched, tmp_path):
    from mtbrl.pipeline.artifacts import ArtifactStore
    from mtbrl.pipeline.collect import task_file, task_seed, train_tasks
    from mtbrl.pipeline.teachers import component_keys, train_teachers

    torch.set_num_threads(1)
    cfg, root = batched
    tasks = train_tasks(cfg)
    paths = [task_file(root / "A", i) for i in range(2)]
    seeds = [task_seed(cfg.data_seed, i) for i in range(2)]

    def train():
        return train_teachers(cfg.distribution, [0, 1], tasks, paths, cfg.teachers, seeds, tmp_path)

    first = train()
    key = first[1]["keys"]["bcq"]
    store = ArtifactStore(tmp_path)
    before, _ = store.load("bcq", key)
    shutil.rmtree(store.dir("bcq", key))  # lost in a crash
    again = train()
    assert again[1]["keys"]["bcq"] == key and again[1]["trained"] == ["bcq"]
    after, _ = store.load("bcq", key)
    for name in ("actor", "critic", "vae"):
        for k in before[name]:
            torch.testing.assert_close(after[name][k], before[name][k], rtol=0, atol=0)
    lone = component_keys(cfg.teachers, sha(paths[1]), seeds[1], cfg.distribution)["bcq"]
    assert key != lone, "a batched teacher's key names its group, not only its own data"


# --- item 7: file modes -------------------------------------------------------------------

@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664)])
def test_files_get_the_mode_the_umask_gives(tmp_path, umask, mode):
    from mtbrl.data import write_task_batch
    from mtbrl.fileio import write_atomic_text

    old = os.umask(umask)
    try:
        write_atomic_text(tmp_path / "a.json", "{}")
        write_task_batch(tmp_path / "task_00.parquet", batch(), {"distribution": "HalfCheetahVel"})
    finally:
        os.umask(old)
    for name in ("a.json", "task_00.parquet"):
        assert (tmp_path / name).stat().st_mode & 0o777 == mode, name


# --- item 8: status after a crash, plot with nothing drawn, MUJOCO_LOG.TXT ----------------

def write_trials(folder: Path, rows: list[dict]) -> None:
    """A hand-made trials.parquet: the given columns of each row, null elsewhere."""
    import pyarrow as pa

    from mtbrl.pipeline.results import write_table
    from mtbrl.pipeline.tune_job import TRIAL_SCHEMA

    write_table(folder / "trials.parquet", pa.Table.from_pylist(
        [{c: r.get(c) for c in TRIAL_SCHEMA.names} for r in rows], schema=TRIAL_SCHEMA))


def test_status_shows_a_dead_drivers_trials_as_interrupted_and_counts_every_trial(tmp_path):
    write_trials(tmp_path, [{"experiment": "x", "trial_id": f"t{i}", "status": s, "params": "{}",
                             "epochs_done": 1, "final_return": -1.0 * i, "best_return": -1.0 * i}
                            for i, s in enumerate(("TERMINATED", "RUNNING"))])
    (tmp_path / "sweep.json").write_text(json.dumps({"experiment": "x", "trials": 4}))
    out = mtbrl("status", str(tmp_path), timeout=60)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == f"{tmp_path.name}: 4 trials — 1 interrupted, 1 terminated, 2 not started"
    assert "RUNNING" not in out.stdout
    assert lines[-1] == f"no sweep is running on {tmp_path}; `mtbrl resume {tmp_path}` continues it"
    from mtbrl.fileio import exclusive_lock
    from mtbrl.pipeline.sweep import LOCK_FILE

    with exclusive_lock(tmp_path / LOCK_FILE, "x"):  # a live driver: its trials do run
        out = mtbrl("status", str(tmp_path), timeout=60)
    assert out.stdout.splitlines()[0] == f"{tmp_path.name}: 4 trials — 1 running, 1 terminated, 2 not started"


def test_status_names_the_settings_that_tell_same_named_trials_apart(tmp_path):
    # one method on two data seeds: both names read HalfCheetahVel-full-seed0-<hash>
    write_trials(tmp_path, [{"experiment": "x", "trial_id": f"HalfCheetahVel-full-seed0-{h}", "status": "TERMINATED",
             "params": json.dumps({"distribution": "HalfCheetahVel", "method": "full", "seed": 0,
                                   "data_seed": ds, "distill.triplet_margin": 2.0}),
             "epochs_done": 1, "final_return": r}
            for h, ds, r in (("aaa", 1, -400.0), ("bbb", 2, -500.0))])
    lines = mtbrl("status", str(tmp_path), timeout=60).stdout.splitlines()
    assert lines[1].endswith("  settings")
    assert lines[2].startswith("HalfCheetahVel-full-seed0-aaa") and lines[2].endswith("  data_seed=1")
    assert lines[3].startswith("HalfCheetahVel-full-seed0-bbb") and lines[3].endswith("  data_seed=2")


def test_plot_with_nothing_drawn_exits_non_zero(tmp_path):
    from mtbrl.pipeline.results import to_table, write_table

    write_table(tmp_path / "metrics.parquet", to_table(results_rows(("neither",))))
    out = mtbrl("plot", str(tmp_path), "--out", str(tmp_path / "figures"))
    assert out.returncode == 2
    assert out.stderr.strip() == (f"mtbrl: error: {tmp_path}: no figure could be drawn from these "
                                  "results (why each was skipped is above)")
    assert all(": skipped: " in line for line in out.stdout.splitlines())


def test_mujoco_writes_no_log_file_into_the_working_directory(tmp_path):
    """MuJoCo's own handler appends every warning to MUJOCO_LOG.TXT in the working directory;
    after `mtbrl.envs` is imported a warning is a Python warning instead. The project's models
    raise none (HalfCheetah's no longer uses the deprecated settotalmass), so a diverging
    simulation raises one."""
    code = ("import mujoco\n"
            "from mtbrl.envs import make_env\n"
            "for name in ('HalfCheetahVel', 'WalkerParam', 'AntDir'):\n"
            "    make_env(name, seed=0).step(make_env(name, seed=0).action_space.sample())\n"
            "env = make_env('HalfCheetahVel', seed=0).unwrapped\n"
            "env.data.qvel[:] = 1e30\n"
            "mujoco.mj_step(env.model, env.data)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=ENV, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert list(tmp_path.iterdir()) == []
    assert "settotalmass" not in out.stderr
    assert "MujocoWarning: MuJoCo: Nan, Inf or huge value" in out.stderr  # not lost: a Python warning


# --- items 1 and 2: Ctrl-C, and a second driver on one experiment ----------------------------

@pytest.mark.timeout(900)  # stages 0-1 of the session's workspace, then a sweep
def test_ctrl_c_on_a_sweep_exits_130_and_a_second_driver_is_refused(
        ray_session, tiny_data, tiny_teachers, tiny_root, tmp_path):
    address = ray_session.get_runtime_context().gcs_address
    sweep = write_yaml(tmp_path / "ctrlc.yaml", {**TINY, "experiment": "ctrlc",
                                                 "set": {"stage2.epochs": 30}})
    other = write_yaml(tmp_path / "other.yaml", {**TINY, "experiment": "ctrlc",
                                                 "grid": {"method": {"grid_search": ["neither"]}}})
    results = tiny_root / "results" / "ctrlc"
    stdout, stderr = tmp_path / "out.txt", tmp_path / "err.txt"
    with open(stdout, "w") as o, open(stderr, "w") as e:
        proc = subprocess.Popen([sys.executable, "-m", "mtbrl.cli", "sweep", str(sweep), "--root",
                                 str(tiny_root), "--address", address], stdout=o, stderr=e, env=ENV,
                                preexec_fn=interruptible)
    try:
        def running() -> bool:
            try:
                return any(t["status"] == "RUNNING" and (t["epochs_done"] or 0) >= 1 for t in
                           pq.read_table(results / "trials.parquet").to_pylist())
            except (OSError, ValueError):
                return False

        wait_for(running, 300, "a trial to report an epoch")
        second = mtbrl("sweep", str(other), "--root", str(tiny_root), "--address", address)
        assert second.returncode == 2, second.stderr[-2000:]
        assert len(error_lines(second)) == 1
        assert (f"experiment 'ctrlc' ({results}) is in use by another live process (pid "
                f"{proc.pid};") in second.stderr
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    out, err = stdout.read_text(), stderr.read_text()
    assert code == 130, err[-3000:]
    assert "trials finished" not in out and "Tuner.restore" not in out + err
    assert err.strip().splitlines()[-1].startswith("mtbrl: interrupted (sweep ctrlc: ")
    # the trial Tune stopped on Ctrl-C is not counted as finished (Tune counts it terminated)
    finished = sum(t["status"] == "TERMINATED" for t in
                   pq.read_table(results / "trials.parquet").to_pylist())
    assert f"(sweep ctrlc: {finished} of 4 trials finished, 0 failed)" in err, err[-1000:]
    assert err.strip().endswith(f"continue the sweep with: mtbrl sweep {sweep} --root {tiny_root} "
                                f"--resume --address {address}")
    status = mtbrl("status", str(results), timeout=60)
    head = status.stdout.splitlines()[0]
    assert head.startswith("ctrlc: 4 trials — ") and "running" not in head and "interrupted" in head


def test_the_installed_command_is_the_entry_that_ends_an_interrupted_run_itself():
    import tomllib

    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"mtbrl": "mtbrl.cli:entry"}  # not main: its 130 would go through finalisation


@pytest.mark.timeout(900)
def test_ctrl_c_on_distill_exits_130_saying_how_to_continue(ray_session, tiny_data, tiny_teachers,
                                                            tiny_root, tmp_path):
    address = ray_session.get_runtime_context().gcs_address
    args = ["distill", "--preset", "tiny", "--root", str(tiny_root), "--address", address,
            "--set", "stage2.epochs=40"]
    stdout, stderr = tmp_path / "out.txt", tmp_path / "err.txt"
    # The interpreter's own teardown is made to crash (an exit handler that dereferences NULL),
    # as a CI run once saw it do (-11 after the line below was printed): the interrupted path
    # must end the process with 130 without running that teardown.
    crashing_teardown = ("import atexit, ctypes, runpy; atexit.register(ctypes.string_at, 0); "
                         "runpy.run_module('mtbrl.cli', run_name='__main__', alter_sys=True)")
    with open(stdout, "w") as o, open(stderr, "w") as e:
        proc = subprocess.Popen([sys.executable, "-c", crashing_teardown, *args], stdout=o,
                                stderr=e, env=ENV, preexec_fn=interruptible)
    try:
        wait_for(lambda: "[full] epoch 1/40" in stdout.read_text(), 300, "the first epoch")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=120) == 130, stderr.read_text()[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
    last = stderr.read_text().strip().splitlines()[-1]
    assert last == (f"mtbrl: interrupted; rerun `mtbrl {' '.join(args)}` to continue from what "
                    "was finished and checkpointed")
