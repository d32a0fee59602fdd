"""Stage 2 through Ray Train: 1 and 2 workers, checkpoints every epoch, exact resume after a
kill, and 2-worker gradients equal to 1-worker ones."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from mtbrl.pipeline import results
from mtbrl.pipeline.artifacts import load_torch
from mtbrl.pipeline.stages import Stages
from mtbrl.pipeline.train_job import first_step_gradients, run_stage2

from learning import SEED, check


@pytest.fixture(scope="module")
def stages(tiny_data, tiny_teachers):
    return Stages(tiny_data[0], tiny_teachers, tiny_data[1])


def checkpoints(run_dir: Path) -> list[Path]:
    return sorted(p for p in (run_dir / "train").glob("checkpoint_*") if p.is_dir())


def registered_epochs(snapshot: Path) -> list[int]:
    """The epochs of the checkpoints Ray Train's manager has registered (what a restart resumes)."""
    try:
        state = json.loads(snapshot.read_text())
    except (OSError, ValueError):  # not written yet, or being replaced
        return []
    return sorted(r["metrics"]["epoch"] for r in state.get("checkpoint_results", []))


def latest_state(run_dir: Path) -> dict:
    return load_torch(checkpoints(run_dir)[-1] / "state.pt")


@pytest.mark.learning
def test_one_worker_run_learns_and_checkpoints_every_epoch(stages, tiny_cfg, tiny_root, tmp_path):
    cfg = tiny_cfg.replace({"stage2.epochs": 3, "stage2.steps_per_epoch": 20,
                            "teachers.checkpoint_every": 100, "seed": SEED})
    rows = run_stage2(cfg, tiny_root, tmp_path / "run", stages, show=False)
    epochs = sorted({r["epoch"] for r in rows})
    assert epochs == [0, 1, 2]
    loss = {r["epoch"]: r["loss"] for r in rows}
    check("1 worker: distillation loss at epoch 2 / epoch 0", loss[2], loss[0])
    evaluated = [r for r in rows if r["task_index"] >= 0]
    assert {r["task_index"] for r in evaluated} == {0, 1}
    assert all(len(r["episode_returns"]) == cfg.evaluation.episodes for r in evaluated)
    assert len(checkpoints(tmp_path / "run")) == 2  # one per epoch, the last two kept
    assert latest_state(tmp_path / "run")["epoch"] == 2


KILL_SCRIPT = """
import sys
from mtbrl.config import load_preset
from mtbrl.pipeline.runtime import ensure_ray
from mtbrl.pipeline.stages import ensure_stages
from mtbrl.pipeline.train_job import run_stage2
ensure_ray(address=sys.argv[1])
cfg = load_preset("tiny", "HalfCheetahVel").replace(
    {"stage2.epochs": 4, "stage2.steps_per_epoch": 60, "stage2.num_workers": 2,
     "seed": int(sys.argv[4])})
stages = ensure_stages(cfg, sys.argv[2], show=False)
run_stage2(cfg, sys.argv[2], sys.argv[3], stages, show=False)
"""


@pytest.mark.learning
def test_two_worker_run_killed_after_epoch_one_resumes_exactly(stages, tiny_cfg, tiny_root,
                                                                tmp_path, ray_session):
    cfg = tiny_cfg.replace({"stage2.epochs": 4, "stage2.steps_per_epoch": 60,
                            "stage2.num_workers": 2, "seed": SEED})
    killed = tmp_path / "killed"
    address = ray_session.get_runtime_context().gcs_address
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, address, str(tiny_root), str(killed),
                             str(SEED)],
                            env={**os.environ, "PYTHONPATH": os.getcwd()})
    # Train resumes from the checkpoints its manager has registered (its snapshot file); a
    # checkpoint folder written but not yet registered when the driver dies is redone
    snapshot = killed / "train" / "checkpoint_manager_snapshot.json"
    deadline = time.time() + 240
    registered: list[int] = []
    while time.time() < deadline and proc.poll() is None and not registered:
        registered = registered_epochs(snapshot)
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    registered = registered_epochs(snapshot)
    assert registered and max(registered) < 3, f"killed mid-run after a checkpoint: {registered}"
    resumed_from = max(registered)
    before = {(r["epoch"], r["task_index"]): r["wall_s"]
              for r in results.read_results(killed / "metrics.parquet").to_pylist()
              if r["epoch"] <= resumed_from}
    assert {e for e, _ in before} == set(range(resumed_from + 1))
    time.sleep(2)  # let Ray reap the dead driver's workers
    rows = run_stage2(cfg, tiny_root, killed, stages, show=False)
    assert sorted({r["epoch"] for r in rows}) == [0, 1, 2, 3]
    after = {(r["epoch"], r["task_index"]): r["wall_s"] for r in rows}
    assert all(after[k] == v for k, v in before.items()), "registered epochs were not trained again"
    assert min(after[k] for k in after if k[0] == 3) > max(before.values()), "the clock goes on"
    keys = [(r["epoch"], r["task_index"]) for r in rows]
    assert len(keys) == len(set(keys)), "no duplicated rows after the resume"
    straight = tmp_path / "straight"
    straight_rows = run_stage2(cfg, tiny_root, straight, stages, show=False)
    loss = {r["epoch"]: r["loss"] for r in straight_rows}
    check("2 workers: distillation loss at epoch 3 / epoch 0", loss[3], loss[0])
    assert len(checkpoints(straight)) == 2 and latest_state(straight)["epoch"] == 3
    a, b = latest_state(killed), latest_state(straight)
    assert a["epoch"] == b["epoch"] == 3
    assert a["algo"]["steps"] == b["algo"]["steps"] == 240
    for name, tensor in a["algo"]["students"].items():
        torch.testing.assert_close(tensor, b["algo"]["students"][name], rtol=0, atol=0)


def test_two_worker_gradients_equal_one_worker_gradients(stages, tiny_cfg, tiny_root, tmp_path):
    one = first_step_gradients(tiny_cfg, tiny_root, stages, 1, tmp_path / "one")
    two = first_step_gradients(tiny_cfg, tiny_root, stages, 2, tmp_path / "two")
    assert one.shape == two.shape and one.abs().sum() > 0
    torch.testing.assert_close(one, two, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("distribution, override, names", [
    ("HalfCheetahVel", {}, "distill.reward_threshold={r} accepted no transition of another task; "
     "raise it or check the reward ensembles"),
    ("WalkerParam", {"distill.next_state_threshold": 0.05},
     "distill.reward_threshold={r} with distill.next_state_threshold=0.05 accepted no transition "
     "of another task; raise them or check the reward and next-state ensembles"),
])
def test_an_empty_relabelled_context_names_every_threshold_that_rejected_it(distribution, override,
                                                                             names):
    """Where tasks differ in dynamics a transition must pass the next-state threshold too: the
    error names it (it named only the reward threshold, which WalkerParam's 0.05 run did not set)."""
    from mtbrl.config import load_preset
    from mtbrl.errors import TrainingError
    from mtbrl.pipeline.train_job import _check

    cfg = load_preset("tiny", distribution).replace(override)
    with pytest.raises(TrainingError) as err:
        _check({"accepted_frac": 0.0}, 3, cfg)
    assert str(err.value) == ("empty context after relabelling in epoch 3: "
                              + names.format(r=cfg.distill.reward_threshold))
    _check({"accepted_frac": 0.3}, 3, cfg)  # some accepted: training goes on
