"""What overlapping stage 2's evaluations with its training saves (pipeline/eval_queue.py).

Runs the same stage-2 schedule twice in this process on a workspace whose stages 0-1 are done
(`mtbrl quickstart` or `mtbrl stages` made them): once waiting for every evaluation, as before,
once evaluating while the next epochs train. Ray gets `--cpus` CPUs for the evaluation tasks
(1, as a quickstart trial's evaluation bundle); the training runs on one thread, as a trial's
Train worker. Prints both wall times, their ratio, and whether the two runs wrote the same rows
(they must: the evaluated policy copies and the seeds are the same).

    python bench/bench_overlap.py --root WS [--epochs 16 --eval-every 4] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mtbrl.cli import apply_sets  # noqa: E402
from mtbrl.config import load_preset  # noqa: E402
from mtbrl.pipeline.runtime import ensure_ray  # noqa: E402
from mtbrl.pipeline.stage2 import evaluation_protocol  # noqa: E402
from mtbrl.pipeline.stages import ensure_stages  # noqa: E402
from mtbrl.pipeline.train_job import run_stage2  # noqa: E402

COMPARED = ("loss", "return", "episode_returns", "mean_return", "gradient_steps")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True, help="a workspace with stages 0-1 done")
    parser.add_argument("--preset", default="quickstart")
    parser.add_argument("--distribution", default="HalfCheetahVel")
    parser.add_argument("--method", default="full")
    parser.add_argument("--epochs", type=int, default=16)
    parser.add_argument("--eval-every", type=int, default=4)
    parser.add_argument("--cpus", type=int, default=1, help="Ray's CPUs for evaluation tasks")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    cfg = apply_sets(load_preset(args.preset, args.distribution, method=args.method).replace(
        {"stage2.epochs": args.epochs, "stage2.eval_every": args.eval_every}), args.set)
    ensure_ray(num_cpus=args.cpus)
    stages = ensure_stages(cfg, args.root, show=False)
    n_evals = sum(evaluation_protocol(cfg, e, args.epochs) is not None for e in range(args.epochs))
    print(f"{args.method} on {args.distribution}: {args.epochs} epochs x "
          f"{cfg.stage2.steps_per_epoch} steps, {n_evals} evaluations", flush=True)
    seconds, rows = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, overlap in (("waiting", False), ("overlapped", True)):
            start = time.time()
            out = run_stage2(cfg, args.root, Path(tmp) / name, stages, in_process=True,
                             show=False, children={"cpus": 1, "overlap": overlap})
            seconds[name] = time.time() - start
            rows[name] = {(r["epoch"], r["task_index"]): tuple(r[c] for c in COMPARED) for r in out}
            final = [r["mean_return"] for r in out if r["epoch"] == args.epochs - 1][0]
            print(f"{name}: {seconds[name]:.1f} s (final test return {final:.1f})", flush=True)
    same = rows["waiting"] == rows["overlapped"]
    print(f"overlapped / waiting: {seconds['overlapped'] / seconds['waiting']:.2f}; "
          f"{seconds['waiting'] - seconds['overlapped']:.0f} s saved; same rows: {same}")


if __name__ == "__main__":
    main()
