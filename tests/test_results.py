"""The results table as a folder of Parquet parts (mtbrl.data.results): read back whole by plain
pandas, a report never rewrites earlier parts, compaction, crash repairs, a writer killed with
SIGKILL at many points and resumed from its checkpoints (every row once), older tables."""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq

from mtbrl.data import results as R

REPO = Path(__file__).resolve().parents[1]


def rows(trial: str, epoch: int, tasks: int = 2) -> list[dict]:
    return [{"experiment": "t", "trial_id": trial, "kind": "stage2", "method": "full",
             "distill.margin": 2.0, "epoch": epoch, "task_index": i, "return": 10.0 * epoch + i,
             "mean_return": 10.0 * epoch + 0.5, "episode_returns": [1.0, 2.0]} for i in range(tasks)]


def parts(table: Path, trial: str) -> list[str]:
    return sorted(p.name for p in (table / trial).glob("*.parquet"))


def stats(table: Path) -> dict:
    return {p: (p.stat().st_ino, p.stat().st_mtime_ns) for p in table.rglob("*.parquet")}


def test_parts_read_back_whole_with_plain_pandas_and_compact(tmp_path):
    table = tmp_path / "metrics.parquet"
    a = R.ResultsWriter(str(table), "trial-a", flush_units=3, flush_s=1e9).start()
    b = R.ResultsWriter(str(table), "trial-b", flush_units=3, flush_s=1e9).start()
    for epoch in range(10):
        for w in (a, b):
            before = stats(table)
            w.add(epoch, rows(w.trial_id, epoch), final=epoch == 9)
            after = stats(table)
            # a report adds at most one part and never rewrites one already written
            assert set(before) <= set(after) and len(after) - len(before) <= 1
            assert all(after[p] == before[p] for p in before)
    assert parts(table, "trial-a") == ["000000-000002.parquet", "000003-000005.parquet",
                                       "000006-000008.parquet", "000009-000009.parquet"]
    frame = pd.read_parquet(table)  # nothing but pandas: the folder is one dataset
    assert len(frame) == 40 and "distill.margin" in frame.columns
    assert len(frame.drop_duplicates(["trial_id", "epoch", "task_index"])) == 40
    whole = R.read_results(str(table)).to_pandas()
    assert len(whole) == 40 and set(R.COLUMNS) <= set(whole.columns)
    compacted = R.compact(str(table), "trial-a")
    assert parts(table, "trial-a") == ["000000-000009.parquet"]
    assert compacted.num_rows == 20
    again = pd.read_parquet(table).sort_values(["trial_id", "epoch", "task_index"])
    assert again.reset_index(drop=True)[["trial_id", "epoch", "task_index", "return"]].equals(
        frame.sort_values(["trial_id", "epoch", "task_index"]).reset_index(drop=True)[
            ["trial_id", "epoch", "task_index", "return"]])


def test_crash_leftovers_are_repaired(tmp_path):
    table = tmp_path / "metrics.parquet"
    w = R.ResultsWriter(str(table), "t", flush_units=2, flush_s=1e9).start()
    for epoch in range(6):
        w.add(epoch, rows("t", epoch))
    assert parts(table, "t") == ["000000-000001.parquet", "000002-000003.parquet",
                                 "000004-000005.parquet"]
    # a compaction killed after writing the merged part, before deleting the others
    merged = R.read_results(str(table / "t"))
    fs, root = R.location(str(table))
    R._write_part(fs, f"{root}/t", 0, 5, merged)
    assert len(pd.read_parquet(table)) == 24  # doubled until repaired
    R.prepare(str(table))
    assert parts(table, "t") == ["000000-000005.parquet"] and len(pd.read_parquet(table)) == 12
    # a run resumed from its epoch-3 checkpoint: what it wrote after epoch 3 goes
    R.ResultsWriter(str(table), "t").start({"written": 3, "pending": []})
    assert parts(table, "t") == ["000000-000003.parquet"]
    assert sorted(pd.read_parquet(table)["epoch"].unique()) == [0, 1, 2, 3]
    # no checkpoint at all: the trial starts afresh, so do its rows
    R.ResultsWriter(str(table), "t").start(None)
    assert parts(table, "t") == []


CHILD = """
import os, pickle, sys, time
from mtbrl.data import results as R
table, ckpt, epochs, stop_at = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
state = pickle.load(open(ckpt, "rb")) if os.path.exists(ckpt) else None
start = state["epoch"] + 1 if state else 0
w = R.ResultsWriter(table, "t", flush_units=3, flush_s=1e9).start(state and state["results"])
for epoch in range(start, epochs):
    w.add(epoch, [{"experiment": "k", "trial_id": "t", "kind": "stage2", "epoch": epoch,
                   "task_index": i, "return": float(epoch)} for i in range(4)],
          final=epoch == epochs - 1)
    if epoch == stop_at:  # the part is written, the checkpoint not yet: the worst moment
        print("between", flush=True)
        time.sleep(60)
    with open(ckpt + ".tmp", "wb") as f:
        pickle.dump({"epoch": epoch, "results": w.state_dict()}, f)
    os.replace(ckpt + ".tmp", ckpt)
    print(epoch, flush=True)
    time.sleep(0.02)
"""


def run_child(table: Path, ckpt: Path, epochs: int, stop_at: int = -1,
              kill_after: str | None = None) -> None:
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(table), str(ckpt), str(epochs),
                             str(stop_at)], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    if kill_after is None:
        assert proc.wait(timeout=120) == 0
        return
    for line in proc.stdout:
        if line.strip() == kill_after:
            break
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)


def test_writer_killed_with_sigkill_and_resumed_has_every_row_once(tmp_path):
    table, ckpt = tmp_path / "metrics.parquet", tmp_path / "ckpt.pkl"
    epochs = 20
    run_child(table, ckpt, epochs, stop_at=5, kill_after="between")  # part [3-5] written
    assert pickle.load(open(ckpt, "rb"))["epoch"] == 4
    assert "000003-000005.parquet" in parts(table, "t")
    run_child(table, ckpt, epochs, kill_after="9")  # killed with rows buffered in memory
    lagging = ckpt.read_bytes()
    run_child(table, ckpt, epochs, kill_after="14")
    ckpt.write_bytes(lagging)  # Tune resumes from an older checkpoint than the last one
    run_child(table, ckpt, epochs)
    frame = pd.read_parquet(table)
    assert sorted(frame["epoch"]) == sorted(e for e in range(epochs) for _ in range(4))
    assert len(frame.drop_duplicates(["epoch", "task_index"])) == len(frame) == epochs * 4


def test_an_older_single_file_table_becomes_parts(tmp_path):
    import pyarrow as pa

    table = tmp_path / "metrics.parquet"
    legacy = {c: None for c in R.COLUMNS if c not in R.SETTINGS} | {c: None for c in R.LEGACY}
    old = pa.Table.from_pylist([{**legacy, "trial_id": t, "epoch": e, "task_index": 0,
                                 "margin": 4.0, "reward_members": 20, "triplet_anchor": "mean"}
                                for t in ("a", "b") for e in range(3)])
    pq.write_table(old, table)
    R.prepare(str(table))
    assert table.is_dir() and parts(table, "a") == ["000000-000002.parquet"]
    frame = R.read_results(str(table)).to_pandas()
    assert len(frame) == 6 and set(frame["distill.margin"]) == {4.0}
    assert set(frame["teachers.reward_ensemble.members"]) == {20}


def test_smoothed_last_value_is_the_mean_of_the_previous_evaluations():
    assert R.smoothed_last([1.0]) is None
    assert R.smoothed_last([1.0, 3.0, 100.0]) == 2.0
    assert R.smoothed_last(list(range(40)) + [1000.0], window=30) == sum(range(10, 40)) / 30


def test_setting_columns_are_named_by_dotted_keys_and_typed_from_the_config():
    schema = R.results_schema(["distill.lr", "method", "distill.q_hidden"])
    names = schema.names
    assert names.index("distill.margin") < names.index("epoch")
    assert "distill.lr" in names and "distill.q_hidden" in names and "margin" not in names
    assert str(schema.field("teachers.reward_ensemble.members").type) == "int64"
    assert str(schema.field("distill.q_hidden").type) == "string"  # a tuple, as JSON
    assert names.count("method") == 1
