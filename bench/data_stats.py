"""What a workspace's collected data holds, per task, from its files' metadata: the SAC's final
return, the mean return of the episodes in the batch, of its last 100, and of windows of
`--window` environment steps (docs/benchmarks.md, "AntGoal with 200K SAC steps"). Nothing is stored.

  python bench/data_stats.py --root WS --distribution AntGoal --window 20000 \\
      --set collect.sac_steps=200000 --set collect.interactions=200000
"""

from __future__ import annotations

import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import workspace_parser  # noqa: E402
from mtbrl.cli import apply_sets  # noqa: E402
from mtbrl.config import load_preset  # noqa: E402
from mtbrl.data import read_metadata  # noqa: E402
from mtbrl.pipeline.collect import collection_dir, task_file, train_tasks  # noqa: E402


def main() -> None:
    p = workspace_parser(__doc__)
    p.add_argument("--window", type=int, default=20000, help="environment steps per window")
    args = p.parse_args()
    if args.window < 1:
        p.error("--window must be >= 1")
    cfg = apply_sets(load_preset(args.preset, args.distribution, data_seed=args.data_seed), args.set)
    data = collection_dir(args.root, cfg)
    print(f"| task | SAC final | episodes | mean episode | last 100 | windows of {args.window} steps |")
    print("|---|---|---|---|---|---|")
    rows = []
    for i in range(len(train_tasks(cfg))):
        meta = read_metadata(task_file(data, i))
        returns = np.asarray(meta["episode_returns"], float)
        curve = meta["sac_return_curve"]
        ends = np.asarray(curve["env_steps"][: len(returns)])
        windows = [returns[(ends > lo) & (ends <= lo + args.window)].mean()
                   for lo in range(0, int(ends[-1]), args.window)]
        rows.append((meta["final_return"], returns.mean(), returns[-100:].mean(), windows))
        print(f"| {i} | {rows[-1][0]:.1f} | {len(returns)} | {rows[-1][1]:.1f} | {rows[-1][2]:.1f} | "
              f"{', '.join(f'{w:.0f}' for w in windows)} |", flush=True)
    width = min(len(r[3]) for r in rows)
    windows = np.mean([r[3][:width] for r in rows], axis=0)
    print(f"| mean | {np.mean([r[0] for r in rows]):.1f} | | {np.mean([r[1] for r in rows]):.1f} | "
          f"{np.mean([r[2] for r in rows]):.1f} | {', '.join(f'{w:.0f}' for w in windows)} |")


if __name__ == "__main__":
    main()
