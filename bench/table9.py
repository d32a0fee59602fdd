"""Table 9 at the paper's data sizes, where this machine reaches them (issue 15, section 3).

Stage 0 and stage 1 of the paper preset (its interactions, SAC length, BCQ sizes and steps) on the
first `--tasks` training tasks of each distribution, with the data-collecting SAC's critics at
`--sac-critics` (default 256 x 256: the paper's 7 x 1024 run at ~2 updates/s on 2 cores), then each
BCQ teacher scored on its own task. Prints, per distribution, the final deterministic SAC return of
the data and the teacher's return (mean +- std over the tasks) beside Table 9's.

    PYTHONPATH=. python bench/table9.py --root /tmp/table9 --distributions HalfCheetahVel UmazeGoal-M

Rerunning the same command resumes: both stages are cached artifacts of the workspace, and the
teachers keep checkpoints (teachers.checkpoint_every), so an interrupted run loses little.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mtbrl.cli import apply_sets  # noqa: E402
from mtbrl.config import load_preset  # noqa: E402
from mtbrl.pipeline.stages import ensure_stages  # noqa: E402

# Table 9: the data-collecting SAC and BCQ on that data, mean +- std over the training tasks
TABLE9 = {"HalfCheetahVel": ((-121.3, 35.3), (-142.7, 29.9)),
          "AntDir": ((920.9, 85.4), (956.6, 83.8)),
          "AntGoal": ((-99.6, 33.9), (-127.8, 36.7)),
          "WalkerParam": ((671.1, 106.4), (692.6, 97.0)),
          "HumanoidDir-M": ((2116.1, 388.6), (2190.9, 370.9)),
          "UmazeGoal-M": ((252.8, 6.5), (258.3, 9.1))}


def config(distribution: str, tasks: int, critics: list[int], sets: list[str]):
    overrides = {"n_train_tasks": tasks, "collect.sac.q_hidden": critics, "device": "cpu"}
    return apply_sets(load_preset("paper", distribution).replace(overrides, where="bench/table9.py"), sets)


def row(distribution: str, stages) -> str:
    sac = np.array([s["final_return"] for s in stages.collect])
    bcq = np.array([s["bcq_return"] for s in stages.teachers])
    (ps, pss), (pb, pbs) = TABLE9[distribution]
    return (f"| {distribution} | {len(sac)} | {sac.mean():.1f} ± {sac.std():.1f} | {ps} ± {pss} "
            f"| {bcq.mean():.1f} ± {bcq.std():.1f} | {pb} ± {pbs} | {bcq.mean() - sac.mean():+.1f} |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--root", required=True, help="workspace folder (reused: rerun to resume)")
    p.add_argument("--distributions", nargs="+", default=["HalfCheetahVel", "UmazeGoal-M"],
                   choices=sorted(TABLE9))
    p.add_argument("--tasks", type=int, default=2, help="training tasks per distribution")
    p.add_argument("--sac-critics", type=int, nargs="+", default=[256, 256], metavar="WIDTH")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a further config override, as on the mtbrl command line")
    p.add_argument("--address", help="Ray cluster address (default: a local cluster)")
    args = p.parse_args()
    rows = []
    for name in args.distributions:
        start = time.time()
        cfg = config(name, args.tasks, args.sac_critics, args.set)
        stages = ensure_stages(cfg, args.root, evaluate=True, address=args.address)
        rows.append(row(name, stages))
        print(f"{name}: stages 0-1 in {(time.time() - start) / 60:.1f} min "
              f"(SAC {cfg.collect.sac_steps} steps, {cfg.collect.interactions} kept; "
              f"BCQ {cfg.teachers.bcq.steps} steps)", flush=True)
    print(f"\nTable 9 beside ours (first {args.tasks} training tasks, SAC critics "
          f"{' x '.join(map(str, args.sac_critics))}; return on the task's own env):\n")
    print("| distribution | tasks | SAC (data, final) | Table 9 SAC | BCQ teacher | Table 9 BCQ | "
          "BCQ - SAC |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
