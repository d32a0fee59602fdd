"""How well can a G_D-sized MLP regress the K teachers' decoders G_i(s, nu) (Eq. 15)?

A diagnostic of docs/benchmarks.md ("Stage 2 at the quickstart scale"): the task is given as a
one-hot instead of z (to take the encoder out of the question), with raw or standardised
observations; it prints the per-dimension MSE on held-out samples at a few step counts. A gait
needs about 0.004 (a single-task fit at that error reproduces the teacher; at 0.006 it stands still).

    python bench/fit_generator.py --root WORKSPACE [--preset quickstart] [--steps 4000] [--lr 1e-3]
"""

from __future__ import annotations

import argparse
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mtbrl.config import load_preset  # noqa: E402
from mtbrl.data import TaskStreams  # noqa: E402
from mtbrl.nets import MLP, adam  # noqa: E402
from mtbrl.pipeline.stage2 import build_algorithm  # noqa: E402
from mtbrl.pipeline.stages import ensure_stages  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True, help="workspace with stages 0-1 of the preset")
    parser.add_argument("--preset", default="quickstart")
    parser.add_argument("--distribution", default="HalfCheetahVel")
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--lr", type=float, default=None, help="default: the preset's distill.lr")
    parser.add_argument("--batch-size", type=int, default=None, help="per task; default: the preset's")
    parser.add_argument("--address", default=None, help="Ray cluster (default: a local one)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = load_preset(args.preset, args.distribution)
    stages = ensure_stages(cfg, args.root, address=args.address, show=False)
    keys = [s["keys"] for s in stages.teachers]
    k = len(keys)
    algo = build_algorithm(cfg, args.root, stages.data_dir, keys, list(range(k)))
    teachers, store = algo.teachers, algo.batches
    mean, std = store.store.obs.mean(0), store.store.obs.std(0) + 1e-3
    eye = torch.eye(k)

    def sample(streams: TaskStreams, n: int):
        """The distillation's own draws (Alg. 4): n transitions of each task, nu from its stream."""
        batch = streams.sample(n)
        obs, act = batch.obs.reshape(k, n, -1), batch.action.reshape(k, n, -1)
        nu = streams.draw(lambda g: torch.randn(n, teachers.latent_dim, generator=g)).clamp(-0.5, 0.5)
        with torch.no_grad():
            _, a_hat, _ = teachers.targets(obs, act, nu)
        return obs, nu, a_hat

    checkpoints = sorted({args.steps // 8, args.steps // 4, args.steps // 2, args.steps})
    for standardise in (False, True):
        torch.manual_seed(0)
        streams = TaskStreams(store, range(k), seed=0)
        net = MLP(store.obs_dim + teachers.latent_dim + k, cfg.distill.g_hidden, store.act_dim)
        opt = adam(net.parameters(), args.lr or cfg.distill.lr)
        held_out = sample(TaskStreams(store, range(k), seed=99), 256)

        def mse(obs, nu, a_hat):
            x = (obs - mean) / std if standardise else obs
            task = eye[:, None].expand(k, obs.shape[1], k)
            return (teachers.max_action * torch.tanh(net(x, nu, task)) - a_hat).square().mean()

        for step in range(1, args.steps + 1):
            loss = mse(*sample(streams, args.batch_size or cfg.distill.batch_size))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if step in checkpoints:
                with torch.no_grad():
                    print(f"{'standardised' if standardise else 'raw'} observations, G {cfg.distill.g_hidden}, "
                          f"step {step}: per-dimension MSE {mse(*held_out).item():.4f}", flush=True)


if __name__ == "__main__":
    main()
