"""A BCQ teacher sizing's return curve: one batched group of teachers trained on a workspace's
collected data, each member scored on its own task every `--eval-every` steps (docs/benchmarks.md,
teacher sizing search). With `--tasks` one of stage 1's groups (0-4, 5-9 at the quickstart preset)
each point is the teacher `mtbrl teachers` makes with that many steps, scored as it scores them. Nothing is stored: the numbers are printed,
a line per checkpoint (mean over the group and per task), then the best checkpoint's mean.

  python bench/teacher_curve.py --root WS --data-seed 0 --tasks 0-4 --steps 40000 \
      --eval-every 5000 --set teachers.bcq.vae_hidden=[750,750]
"""

from __future__ import annotations

import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from mtbrl.algos.bcq import BCQ  # noqa: E402
from common import task_range, workspace_parser  # noqa: E402
from mtbrl.cli import apply_sets  # noqa: E402
from mtbrl.config import load_preset  # noqa: E402
from mtbrl.data import MultiTaskBatch, TaskBatch, read_metadata  # noqa: E402
from mtbrl.envs import get_distribution  # noqa: E402
from mtbrl.pipeline.collect import collection_dir, task_file, task_seed, train_tasks  # noqa: E402
from mtbrl.errors import TrainingError  # noqa: E402
from mtbrl.pipeline.runtime import rng_state, seed_everything, set_rng_state  # noqa: E402
from mtbrl.pipeline.teachers import evaluate_bcq, own_task_seed  # noqa: E402


def main() -> None:
    p = workspace_parser(__doc__)
    p.add_argument("--tasks", default="0-4", help="the group, e.g. 0-4 or 0,3,8")
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--eval-every", type=int, default=5000)
    p.add_argument("--episodes", type=int, help="default: teachers.bcq.eval_episodes")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    cfg = load_preset(args.preset, args.distribution, data_seed=args.data_seed)
    cfg = apply_sets(cfg, args.set)
    bcq_cfg, spec = cfg.teachers.bcq, get_distribution(args.distribution)
    data, tasks = collection_dir(args.root, cfg), train_tasks(cfg)
    members = task_range(args.tasks)
    episodes = args.episodes or bcq_cfg.eval_episodes
    if args.steps < 1 or args.eval_every < 1:
        p.error("--steps and --eval-every must be >= 1")
    sac = [read_metadata(task_file(data, i)).get("final_return") for i in members]
    batches = [TaskBatch.load(task_file(data, i), args.distribution) for i in members]
    seed = task_seed(args.data_seed, members[0])
    seed_everything(seed)
    generator = torch.Generator().manual_seed(seed)
    agent = BCQ(spec.obs_dim, spec.act_dim, spec.max_action, bcq_cfg, members=len(members))
    multi = MultiTaskBatch(batches)
    print(f"# {args.distribution} data seed {args.data_seed}, tasks {members}; actor "
          f"{bcq_cfg.actor_hidden} critics {bcq_cfg.critic_hidden} VAE {bcq_cfg.vae_hidden} "
          f"lr {bcq_cfg.lr} batch {bcq_cfg.batch_size} candidates {bcq_cfg.n_candidates}")
    print(f"# SAC data final returns: {[round(s, 1) if s is not None else None for s in sac]}",
          flush=True)
    best, train_s, start = None, 0.0, time.perf_counter()
    while agent.steps < args.steps:
        t0 = time.perf_counter()
        for _ in range(min(args.eval_every, args.steps - agent.steps)):
            metrics = agent.update(multi.sample(bcq_cfg.batch_size, generator))
            if any(v != v for v in metrics.values()):
                raise TrainingError(f"NaN loss at step {agent.steps}: {metrics}")
        train_s += time.perf_counter() - t0
        # building each member's lone BCQ draws its (then overwritten) initial weights from
        # torch's global stream, which training also draws from: put it back, so each point is
        # the teacher the pipeline trains with `steps` = that point (evaluate_bcq's own seeding
        # is inside fork_rng; without this the 200-step point of tasks 0,1 moved -751.0 -> -751.8)
        saved = rng_state()
        returns = []
        for j, i in enumerate(members):
            lone = BCQ(spec.obs_dim, spec.act_dim, spec.max_action, bcq_cfg)
            lone.load_state_dict(agent.member_state(j))
            seed_i = own_task_seed(task_seed(args.data_seed, i))
            returns.append(evaluate_bcq(lone, args.distribution, tasks[i], episodes,
                                        cfg.evaluation.horizon, seed_i, cfg.env))
        set_rng_state(saved)
        mean = sum(returns) / len(returns)
        best = mean if best is None else max(best, mean)
        print(f"step {agent.steps:6d}  mean {mean:8.1f}  per task {[round(r) for r in returns]}  "
              f"train {agent.steps * len(members) / train_s:6.0f} teacher-steps/s", flush=True)
    known = [s for s in sac if s is not None]
    print(f"done: {len(members)} teachers x {args.steps} steps in "
          f"{(time.perf_counter() - start) / 60:.1f} min; last mean {mean:.1f}, best checkpoint "
          f"mean {best:.1f}; SAC data mean "
          f"{sum(known) / len(known) if known else float('nan'):.1f}")


if __name__ == "__main__":
    main()
