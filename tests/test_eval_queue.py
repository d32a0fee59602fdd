"""Stage 2's evaluations overlapped with training (pipeline/eval_queue.py): the rows are those of
evaluations waited for at once, in epoch order, and a run stopped while an evaluation was under
way resumes it from the checkpoint and writes the same rows."""

from __future__ import annotations

import pytest

from mtbrl.pipeline import results
from mtbrl.pipeline.artifacts import load_torch
from mtbrl.pipeline.stages import Stages
from mtbrl.pipeline.train_job import STATE_FILE, LocalSession, stage2_config, stage2_loop

from learning import SEED

COMPARED = ("loss", "return", "first_episode_return", "episode_returns", "mean_return",
            "gradient_steps")


class Stopped(Exception):
    pass


class StopAfter(LocalSession):
    """A LocalSession that ends the run (as a crash would) once epoch `epoch` is checkpointed."""

    def __init__(self, run_dir, epoch: int):
        super().__init__(run_dir)
        self.epoch = epoch

    def report(self, metrics, checkpoint_dir):
        super().report(metrics, checkpoint_dir)
        if metrics["epoch"] == self.epoch:
            raise Stopped


@pytest.fixture(scope="module")
def stages(tiny_data, tiny_teachers):
    return Stages(tiny_data[0], tiny_teachers, tiny_data[1])


def run(cfg, root, stages, run_dir, session=None, **children):
    config = stage2_config(cfg, root, run_dir, stages, "manual", "t", children={"cpus": 1, **children})
    stage2_loop(config, session or LocalSession(run_dir))
    return config["table"]


def rows_of(table) -> list[dict]:
    return results.read_results(table).to_pylist()


def key(r: dict) -> tuple:
    return r["epoch"], r["task_index"]


def assert_same_rows(rows: list[dict], expected: list[dict], name: str) -> None:
    assert len(rows) == len(set(map(key, rows))), f"{name}: a row written twice"
    assert sorted(map(key, rows)) == sorted(map(key, expected)), name
    by_key = {key(r): r for r in rows}
    for r in expected:
        for column in COMPARED:
            assert by_key[key(r)][column] == r[column], (name, key(r), column)


def test_overlapped_evaluations_write_the_rows_of_waited_ones_and_resume(
        stages, tiny_cfg, tiny_root, tmp_path, ray_session):
    # evaluations after epochs 1 and 3 overlap with the next epochs; epoch 4 is the last
    cfg = tiny_cfg.replace({"stage2.epochs": 5, "stage2.steps_per_epoch": 2,
                            "stage2.eval_every": 2, "seed": SEED})
    waited = rows_of(run(cfg, tiny_root, stages, tmp_path / "waited", overlap=False))
    overlapped = rows_of(run(cfg, tiny_root, stages, tmp_path / "overlapped"))
    assert sorted({r["epoch"] for r in waited if r["task_index"] >= 0}) == [1, 3, 4]
    assert_same_rows(overlapped, waited, "overlapped")
    # no CPUs reserved for child tasks (a sweep's children_per_trial: 0): evaluated in-process
    inline = rows_of(run(cfg, tiny_root, stages, tmp_path / "inline", cpus=None))
    assert_same_rows(inline, waited, "in-process")

    # stopped right after epoch 1's checkpoint: its evaluation had only started
    stopped = tmp_path / "stopped"
    with pytest.raises(Stopped):
        run(cfg, tiny_root, stages, stopped, session=StopAfter(stopped, 1))
    state = load_torch(sorted((stopped / "checkpoints").glob("epoch_*"))[-1] / STATE_FILE)
    assert state["epoch"] == 1 and state["evaluation"]["epoch"] == 1
    assert [e for e, *_ in state["evaluation"]["held"]] == [1]
    assert_same_rows(rows_of(run(cfg, tiny_root, stages, stopped)), waited, "resumed")
