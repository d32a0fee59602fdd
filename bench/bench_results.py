"""Results writing at the paper ablations' size: ~72 trials x 1000 epochs x 8 test tasks.

A synthetic stream written the way a sweep writes it: every trial's stage-2 loop hands each
epoch's rows to its `ResultsWriter` (a Parquet part every FLUSH_UNITS epochs), the driver's
`ResultsCallback` records each report in trials.parquet, and each finished trial is compacted.
The trials report in turn, epoch by epoch, as concurrent trials do. Prints the total write time,
the time per report over the reports of the first and of the last `--window` epochs (a whole
number of part periods; they must not grow with the table), and the time to read the whole table
back with pandas and with mtbrl.

`--old N` also times the single-file upsert of earlier versions (each report rereads and
rewrites the whole table) over its first N reports, for comparison.

    PYTHONPATH=. python bench/bench_results.py [--trials 72] [--epochs 1000] [--tasks 8]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from mtbrl.config import load_preset
from mtbrl.pipeline import results
from mtbrl.pipeline.trials import TRIAL_KEY, Plan, Trial
from mtbrl.pipeline.tune_job import ResultsCallback

METHODS = ("full", "no_relabelling", "no_triplet", "neither")
METRICS = {"loss": 1.0, "q_loss": 0.5, "g_loss": 0.2, "xi_loss": 0.1, "kl": 0.01,
           "triplet_loss": 0.3, "accepted_frac": 0.7}


def make_plan(root: Path, n_trials: int) -> tuple[Plan, dict]:
    cfg0 = load_preset("paper", "AntDir")
    trials, idents = {}, {}
    for k in range(n_trials):
        cfg = cfg0.replace({"method": METHODS[k % 4], "seed": k // 4 % 3})
        name = f"AntDir-{cfg.method}-seed{cfg.seed}-{k:04d}"
        params = {"distribution": "AntDir", "seed": cfg.seed, "data_seed": 0, "method": cfg.method}
        trials[name] = Trial(name, "stage2", params, cfg)
        idents[name] = results.identity(cfg, "bench", name, params, (3600.0, 7200.0),
                                        {"data": "AntDir-0123", "teachers": ["k"] * 30},
                                        ("method",))
    plan = Plan("bench", str(root), str(root / "results" / "bench" / "metrics.parquet"), trials,
                ("method",), stage_times={n: (3600.0, 7200.0, "{}") for n in trials})
    return plan, idents


def epoch_rows(ident: dict, epoch: int, tasks: int) -> list[dict]:
    base = {**ident, "kind": "stage2", "epoch": epoch, "gradient_steps": 100 * (epoch + 1),
            "wall_s": 5.0 * (epoch + 1), **METRICS, "split": "test", "mean_return": 100.0 + epoch}
    return [{**base, "task_index": i, "task": f'{{"goal": {i}}}', "return": 100.0 + epoch + i,
             "first_episode_return": 50.0, "episode_returns": [50.0, 60.0, 90.0 + i, 100.0, 110.0]}
            for i in range(tasks)]


def old_upsert(path: Path, rows: list[dict], schema: pa.Schema) -> None:
    """Earlier versions: read the whole table, drop the rows being replaced, rewrite it."""
    new = results.to_table(rows, schema)
    if path.exists():
        old = pq.read_table(path)
        keys = {tuple(r[k] for k in results.ROW_KEY) for r in new.select(list(results.ROW_KEY)).to_pylist()}
        keep = [tuple(r[k] for k in results.ROW_KEY) not in keys
                for r in old.select(list(results.ROW_KEY)).to_pylist()]
        new = pa.concat_tables([old.filter(pa.array(keep, pa.bool_())), new])
    results.write_table(path, new)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=72)
    ap.add_argument("--epochs", type=int, default=1000)
    ap.add_argument("--tasks", type=int, default=8)
    ap.add_argument("--window", type=int, default=results.FLUSH_UNITS,
                    help="epochs whose reports are averaged at the start and at the end")
    ap.add_argument("--old", type=int, default=0, help="also time the old upsert over N reports")
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench_results_"))
    try:
        plan, idents = make_plan(root, args.trials)
        out = root / "results" / "bench"
        callback = ResultsCallback(out, plan, show=False)
        schema = results.results_schema(plan.settings)
        writers = {n: results.ResultsWriter(plan.table, n, schema).start() for n in plan.trials}
        handles = {n: SimpleNamespace(config={TRIAL_KEY: n}, trial_id=f"t{k:05d}")
                   for k, n in enumerate(plan.trials)}
        for h in handles.values():
            callback.on_trial_start(0, [], h)
        per_report: list[float] = []
        compact_s = 0.0
        start = time.perf_counter()
        for epoch in range(args.epochs):
            last = epoch == args.epochs - 1
            for name, writer in writers.items():
                rows = epoch_rows(idents[name], epoch, args.tasks)  # what the loop builds anyway
                t0 = time.perf_counter()
                writer.add(epoch, rows, final=last)  # the trial's side
                callback.on_trial_result(0, [], handles[name], {"epoch": epoch, "mean_return": 1.0,
                                                                "wall_s": 5.0 * epoch})
                per_report.append(time.perf_counter() - t0)
        for name in plan.trials:
            t0 = time.perf_counter()
            callback.on_trial_complete(0, [], handles[name])  # compaction + trials.parquet
            compact_s += time.perf_counter() - t0
        total = sum(per_report) + compact_s
        wall = time.perf_counter() - start
        n = len(per_report)
        w = min(args.window, args.epochs) * args.trials
        print(f"{args.trials} trials x {args.epochs} epochs x {args.tasks} tasks: {n} reports, "
              f"{n * args.tasks} rows")
        print(f"total write time {total:.1f} s (reports {sum(per_report):.1f} s, compaction of "
              f"{args.trials} trials {compact_s:.1f} s; {wall:.1f} s with building the rows)")
        print(f"time per report: first {w} (epochs 1-{w // args.trials}) "
              f"{1e3 * sum(per_report[:w]) / w:.3f} ms, last {w} {1e3 * sum(per_report[-w:]) / w:.3f} ms, "
              f"max {1e3 * max(per_report):.1f} ms")
        parts = sum(1 for _ in Path(plan.table).rglob("*.parquet"))
        t0 = time.perf_counter()
        frame = pd.read_parquet(plan.table)
        pandas_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        table = results.read_results(plan.table)
        mtbrl_s = time.perf_counter() - t0
        assert len(frame) == table.num_rows == n * args.tasks, (len(frame), table.num_rows)
        assert len(frame.drop_duplicates(["trial_id", "epoch", "task_index"])) == len(frame)
        print(f"read the whole table ({len(frame)} rows, {parts} parts): pandas.read_parquet "
              f"{pandas_s:.2f} s, mtbrl read_results {mtbrl_s:.2f} s")
        if args.old:
            path, times = root / "old.parquet", []
            names = list(plan.trials)
            for k in range(args.old):
                name, epoch = names[k % len(names)], k // len(names)
                rows = epoch_rows(idents[name], epoch, args.tasks)
                t0 = time.perf_counter()
                old_upsert(path, rows, schema)
                times.append(time.perf_counter() - t0)
            w = max(1, min(100, args.old // 4))
            print(f"old single-file upsert over {args.old} reports: first {w} "
                  f"{1e3 * sum(times[:w]) / w:.1f} ms/report, last {w} "
                  f"{1e3 * sum(times[-w:]) / w:.1f} ms/report at {args.old * args.tasks} rows")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
