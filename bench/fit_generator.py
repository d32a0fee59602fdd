"""How well can a G_D-sized MLP regress the K teachers' decoders G_i(s, nu) (Eq. 15)?

A diagnostic of docs/benchmarks.md ("Stage 2 at the quickstart scale"). The encoder is taken out
of the question: the task reaches G as a fixed code, a one-hot (`--task-code onehot`), the task
parameter itself, standardised (`velocity`: one smooth scalar, as a well-trained z would be), or
nothing (`none`: the best a G that ignores z can do). It prints the per-dimension MSE on held-out
samples at a few step counts, with raw or standardised observations. With `--rollout 0,5,9` it
then drives those training tasks with the fitted G in the teacher's place (candidates from G,
the teacher's xi and Q1 choose, Eq. 17) and prints the return beside the teacher's own and
standing still's.

    python bench/fit_generator.py --root WORKSPACE [--task-code onehot] [--steps 4000] [--lr 3e-3]
        [--observations raw|standardised|both] [--schedule cosine] [--rollout 0,5,9]
        [--set distill.g_hidden=[512,512]]
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import decoder_targets, workspace_algorithm  # noqa: E402

from mtbrl.algos.online import rollout  # noqa: E402
from mtbrl.data import TaskStreams  # noqa: E402
from mtbrl.envs import make_env, task_set  # noqa: E402
from mtbrl.nets import MLP, adam  # noqa: E402
from mtbrl.pipeline.artifacts import ArtifactStore  # noqa: E402
from mtbrl.pipeline.stage2 import load_bcq  # noqa: E402


def task_codes(kind: str, distribution: str, k: int) -> torch.Tensor:
    """(K, width) codes of the K training tasks."""
    if kind == "onehot":
        return torch.eye(k)
    if kind == "none":
        return torch.zeros(k, 1)
    params = torch.tensor(np.asarray(task_set(distribution, "train"), dtype=np.float32)).reshape(k, -1)
    return (params - params.mean(0)) / (params.std(0) + 1e-6)


def episode(env, act) -> float:
    """One episode's return from reset seed 0 (the same episode for every policy compared)."""
    return rollout(env, act, 1, seed=0)[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True, help="workspace with stages 0-1 of the preset")
    parser.add_argument("--preset", default="quickstart")
    parser.add_argument("--distribution", default="HalfCheetahVel")
    parser.add_argument("--task-code", choices=("onehot", "velocity", "none"), default="onehot")
    parser.add_argument("--observations", choices=("raw", "standardised", "both"), default="both")
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--lr", type=float, default=None, help="default: the preset's distill.lr")
    parser.add_argument("--schedule", choices=("constant", "cosine"), default="constant",
                        help="the learning rate over --steps (cosine: down to 0 at the last step)")
    parser.add_argument("--batch-size", type=int, default=None, help="per task; default: the preset's")
    parser.add_argument("--rollout", default="", help="training-task indices to drive with the last fitted G")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="e.g. distill.g_hidden=[512,512,512] (stages 0-1 keys change the workspace)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--address", default=None, help="Ray cluster (default: a local one)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cfg, keys, algo = workspace_algorithm(args.root, args.preset, args.distribution, args.set,
                                          address=args.address)
    k = len(keys)
    teachers, store = algo.teachers, algo.batches
    mean, std = store.store.obs.mean(0), store.store.obs.std(0) + 1e-3
    codes = task_codes(args.task_code, args.distribution, k)

    def sample(streams: TaskStreams, n: int):
        return decoder_targets(teachers, streams, k, n)

    checkpoints = sorted({args.steps // 8, args.steps // 4, args.steps // 2, args.steps})
    modes = {"raw": (False,), "standardised": (True,), "both": (False, True)}[args.observations]
    for standardise in modes:
        torch.manual_seed(0)
        streams = TaskStreams(store, range(k), seed=0)
        net = MLP(store.obs_dim + teachers.latent_dim + codes.shape[1], cfg.distill.g_hidden, store.act_dim)
        opt = adam(net.parameters(), args.lr or cfg.distill.lr)
        sched = (torch.optim.lr_scheduler.CosineAnnealingLR(opt, args.steps)
                 if args.schedule == "cosine" else None)
        held_out = sample(TaskStreams(store, range(k), seed=99), 256)

        def generate(obs, nu, code):
            x = (obs - mean) / std if standardise else obs
            return teachers.max_action * torch.tanh(net(x, nu, code.expand(*obs.shape[:-1], -1)))

        def mse(obs, nu, a_hat):
            return (generate(obs, nu, codes[:, None]) - a_hat).square().mean()

        for step in range(1, args.steps + 1):
            loss = mse(*sample(streams, args.batch_size or cfg.distill.batch_size))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if sched is not None:
                sched.step()
            if step in checkpoints:
                with torch.no_grad():
                    print(f"{'standardised' if standardise else 'raw'} observations, {args.task_code} task code, "
                          f"G {cfg.distill.g_hidden}, step {step}: per-dimension MSE {mse(*held_out).item():.4f}",
                          flush=True)
    tasks, artifacts = task_set(args.distribution, "train"), ArtifactStore(args.root)
    for i in [int(t) for t in args.rollout.split(",") if t]:
        bcq, env = load_bcq(artifacts, keys[i]["bcq"], cfg), make_env(args.distribution, task=tasks[i])
        n = cfg.teachers.bcq.n_candidates

        @torch.no_grad()
        def fitted(obs):
            cond = torch.as_tensor(obs, dtype=torch.float32).reshape(1, 1, -1).expand(1, n, -1)
            nu = torch.randn(1, n, teachers.latent_dim).clamp(-0.5, 0.5)
            cand = bcq.actor(cond, generate(cond, nu, codes[i]))
            return cand[0, bcq.q1(cond, cand).reshape(-1).argmax()].numpy()

        zero = np.zeros(store.act_dim, dtype=np.float32)
        print(f"training task {i} ({tasks[i]}): fitted G with the teacher's xi and Q {episode(env, fitted):.1f}, "
              f"teacher {episode(env, lambda o: bcq.act(o[None])[0]):.1f}, "
              f"standing still {episode(env, lambda o: zero):.1f}", flush=True)


if __name__ == "__main__":
    main()
