"""The stage-1 teachers of a workspace re-scored on more episodes: per task, the one episode stage 1
recorded (`teachers.bcq.eval_episodes`, reproduced exactly) beside the mean of `--episodes` other
episodes, then the means over the tasks (docs/benchmarks.md, "AntGoal with 200K SAC steps"). It
tells evaluation noise from a teacher that falls short of its data. Nothing is stored.

  python bench/teacher_episodes.py --root WS --distribution AntGoal --episodes 5 \\
      --set collect.sac_steps=200000 --set collect.interactions=200000

`--set` must give the data and teachers' settings as they were made (a sweep file's `set:`), so the
content keys find them. Task i's other episodes start from seed `--seed` + 100 i.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import task_range, workspace_parser  # noqa: E402
from mtbrl.cli import apply_sets  # noqa: E402
from mtbrl.config import load_preset  # noqa: E402
from mtbrl.data import read_metadata  # noqa: E402
from mtbrl.envs import task_set  # noqa: E402
from mtbrl.pipeline.artifacts import ArtifactStore  # noqa: E402
from mtbrl.pipeline.collect import collection_dir, task_file, task_seed  # noqa: E402
from mtbrl.pipeline.stage2 import load_bcq  # noqa: E402
from mtbrl.pipeline.teachers import evaluate_bcq, own_task_seed, teacher_keys  # noqa: E402


def main() -> None:
    p = workspace_parser(__doc__)
    p.add_argument("--tasks", help="e.g. 0-4 or 0,4 (default: every training task)")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--seed", type=int, default=777)
    args = p.parse_args()
    if args.episodes < 1:
        p.error("--episodes must be >= 1")
    torch.set_num_threads(1)
    cfg = apply_sets(load_preset(args.preset, args.distribution, data_seed=args.data_seed), args.set)
    data, store = collection_dir(args.root, cfg), ArtifactStore(args.root)
    keys = teacher_keys(cfg, data)  # the teachers' keys depend on their batched groups
    tasks = task_set(args.distribution, "train")[: cfg.n_train_tasks or None]
    members = task_range(args.tasks) if args.tasks else range(len(tasks))
    horizon, rows = cfg.evaluation.horizon, []
    print(f"| task | SAC data, final | teacher, stage 1's episode | teacher, {args.episodes} other episodes |")
    print("|---|---|---|---|")
    for i in members:
        teacher = load_bcq(store, keys[i]["bcq"], cfg)
        sac = read_metadata(task_file(data, i)).get("final_return", float("nan"))
        once = evaluate_bcq(teacher, args.distribution, tasks[i], cfg.teachers.bcq.eval_episodes,
                            horizon, own_task_seed(task_seed(args.data_seed, i)), cfg.env)
        more = evaluate_bcq(teacher, args.distribution, tasks[i], args.episodes, horizon,
                            args.seed + 100 * i, cfg.env)
        rows.append((sac, once, more))
        print(f"| {i} | {sac:.1f} | {once:.1f} | {more:.1f} |", flush=True)
    sac, once, more = np.mean(rows, axis=0)
    print(f"| mean | {sac:.1f} | {once:.1f} | {more:.1f} |")


if __name__ == "__main__":
    main()
