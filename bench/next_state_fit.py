"""How close to the truth can WalkerParam's next-state ensemble get, and at what cost? One task's
ensemble (Alg. 2, Table 3) trained on its batch, its relabelled s' on the other tasks' states
measured against the simulator (bench/oracle_relabel.py's tables) beside the gap of keeping
their own s' (issue 15).

    python bench/next_state_fit.py --root WORKSPACE [--task 0] [--lr 3e-4 1e-3]
        [--steps 16000] [--members 20] [--hidden 128 128 128] [--every 2000]

Every `--every` steps it prints, per learning rate: the mean absolute error per dimension of the
ensemble mean on its own task's states and on the other tasks' (all, and where the ensemble's
mean std is below the distribution's threshold), the fraction so accepted, and the seconds per
step. Relabelling helps only where the error is below the gap. Needs the tables: run
`bench/oracle_relabel.py --root WORKSPACE --check` first.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from oracle_relabel import ORACLE_FILE  # noqa: E402

from mtbrl.algos.ensembles import EnsembleTrainer, PredictionEnsemble  # noqa: E402
from mtbrl.config import EnsembleConfig, load_preset  # noqa: E402
from mtbrl.data import TaskBatch  # noqa: E402
from mtbrl.pipeline.collect import collection_dir  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True)
    parser.add_argument("--task", type=int, default=0)
    parser.add_argument("--lr", type=float, nargs="+", default=[3e-4, 1e-3])
    parser.add_argument("--steps", type=int, default=16000)
    parser.add_argument("--every", type=int, default=2000)
    parser.add_argument("--members", type=int, default=20)
    parser.add_argument("--hidden", type=int, nargs="+", default=[128, 128, 128])
    parser.add_argument("--batch-size", type=int, default=128)
    parser.add_argument("--probe", type=int, default=2000, help="states per task measured")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cfg = load_preset("quickstart", "WalkerParam")
    threshold = cfg.distill.next_state_threshold
    data = collection_dir(args.root, cfg)  # the quickstart's stage-0 folder of this workspace
    batches = [TaskBatch.load(p, "WalkerParam") for p in sorted(data.glob("task_*.parquet"))]
    with np.load(data / ORACLE_FILE) as f:
        truth, exact = f["next"][args.task], f["exact"]
    starts = np.cumsum([0] + [len(b) for b in batches])
    rng = np.random.default_rng(0)
    probes = []  # (task j, obs, action, true s' under args.task, j's own s')
    for j, b in enumerate(batches):
        rows = np.flatnonzero(exact[starts[j]:starts[j + 1]])
        rows = rng.choice(rows, min(args.probe, len(rows)), replace=False)
        probes.append((j, b.obs[rows], b.action[rows], torch.as_tensor(truth[starts[j] + rows]),
                       b.next_obs[rows]))
    gap = np.mean([(nxt - t).abs().mean().item() for j, _, _, t, nxt in probes if j != args.task])
    print(f"WalkerParam task {args.task}: {args.members} members x {args.hidden}, batch "
          f"{args.batch_size}; other tasks' own s' are {gap:.4f} from the truth (the gap); "
          f"threshold {threshold}")
    for lr in args.lr:
        cfg = EnsembleConfig(members=args.members, hidden=tuple(args.hidden), lr=lr,
                             batch_size=args.batch_size, steps=args.steps)
        torch.manual_seed(0)
        model = PredictionEnsemble(batches[0].obs_dim, batches[0].act_dim, "next_state", cfg)
        trainer = EnsembleTrainer(model, batches[args.task])
        gen = torch.Generator().manual_seed(0)
        spent = 0.0
        for step in range(1, args.steps + 1):
            start = time.perf_counter()
            trainer.update(gen)
            spent += time.perf_counter() - start
            if step % args.every:
                continue
            own, other, other_acc, accepted, gap_acc = [], [], [], [], []
            for j, obs, act, t, nxt in probes:
                mean, std = model.mean_std(obs, act)
                err = (mean - t).abs().mean(-1)
                ok = std.mean(-1) < threshold
                if j == args.task:
                    own.append(err.mean().item())
                else:
                    other.append(err.mean().item())
                    accepted.append(ok.float().mean().item())
                    if ok.any():
                        other_acc.append(err[ok].mean().item())
                        gap_acc.append((nxt - t).abs().mean(-1)[ok].mean().item())
            print(f"lr {lr:g} step {step}: own {np.mean(own):.4f}, other tasks "
                  f"{np.mean(other):.4f} (accepted {np.mean(other_acc):.4f}, {np.mean(accepted):.1%}, "
                  f"their gap {np.mean(gap_acc):.4f}); {spent / step * 1e3:.1f} ms/step", flush=True)


if __name__ == "__main__":
    main()
