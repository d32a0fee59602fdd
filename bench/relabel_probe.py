"""How right are the relabelled rewards? For a workspace's stage-1 reward ensembles (Alg. 3): per
pair (ensemble of task i, transitions of task j), the fraction accepted at the distribution's
threshold and, on HalfCheetahVel and WalkerParam, the mean absolute error of the relabelled reward
(and WalkerParam's next state) against the truth of task i, over all and over the accepted
transitions. Tasks sorted by parameter. A diagnostic of docs/benchmarks.md (issues 14 and 15).

    python bench/relabel_probe.py --root WORKSPACE [--preset quickstart] [--set KEY=VALUE ...]

HalfCheetahVel's reward is -|v - g| - 0.05 |a|^2: a transition of task j gives |v - g_j| exactly
(its own reward and action); the sign of v - g_j is read from the torso's displacement, so the true
reward of every other task i follows. WalkerParam's truth is simulated (oracle_relabel.simulate):
its observation is the whole state but the x position, on which the dynamics do not depend, so
task i's simulator is set to s of task j's transition and stepped with a (transitions with a
velocity at the observation's clip, |v| = 10, are left out). Beside each error stands what
keeping task j's own s' or r would have cost (the dynamics gap): relabelling helps only where its
error is below that gap. Other distributions print the acceptance only. Last, the time of one
stage-2 step's relabelling (every task's context through every ensemble) on --threads.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import median_time, workspace_algorithm  # noqa: E402
from oracle_relabel import exact_states, simulate  # noqa: E402

from mtbrl.envs import make_env  # noqa: E402


def cheetah_velocity(obs: np.ndarray, action: np.ndarray, reward: np.ndarray,
                     next_obs: np.ndarray, g: float, dt: float, ctrl: float) -> np.ndarray:
    """v of each transition of task g: g +- (its |v - g|), the sign the torso's displacement's
    (the observation's last 3 entries are the torso's position); dt and the control-cost weight
    `ctrl` are the env's."""
    gap = -(reward + ctrl * np.square(action).sum(-1))
    approx = (next_obs[:, -3] - obs[:, -3]) / dt
    return np.where(np.abs(g + gap - approx) < np.abs(g - gap - approx), g + gap, g - gap)


def walker_truth(tasks: list, obs: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(s', r) of every task's simulator from each (s, a) of WalkerParam: (K, M, 17), (K, M)."""
    parts = [simulate(task, obs.astype(np.float64), action, threads=1) for task in tasks]
    return np.stack([p[0] for p in parts]), np.stack([p[1] for p in parts])


def walker_report(algo, batches, cfg, args, rng) -> None:
    """Relabelling error against the simulated truth, beside the gap of keeping j's own values."""
    tasks = [b.metadata["task"] for b in batches]
    k = len(batches)
    names = ("accepted", "ns_err", "ns_err_acc", "ns_gap", "ns_gap_acc", "r_err", "r_err_acc", "r_gap")
    stats = {name: np.full((k, k), np.nan) for name in names}
    for j, b in enumerate(batches):
        idx = torch.as_tensor(rng.choice(len(b), min(args.transitions, len(b)), replace=False))
        idx = idx[exact_states(b.obs[idx].numpy())]
        obs, act, nxt, rew = b.obs[idx], b.action[idx], b.next_obs[idx], b.reward[idx, 0]
        reward, new_next, ok = algo.relabeller(obs, act, nxt, cfg.distill.reward_threshold,
                                               cfg.distill.next_state_threshold)
        true_next, true_rew = walker_truth(tasks, obs.numpy(), act.numpy())
        for i in range(k):
            mask = ok[i].numpy()
            ns_err = np.abs(new_next[i].numpy() - true_next[i]).mean(-1)
            ns_gap = np.abs(nxt.numpy() - true_next[i]).mean(-1)
            r_err = np.abs(reward[i, :, 0].numpy() - true_rew[i])
            r_gap = np.abs(rew.numpy() - true_rew[i])
            row = {"accepted": mask.mean(), "ns_err": ns_err.mean(), "ns_gap": ns_gap.mean(),
                   "r_err": r_err.mean(), "r_gap": r_gap.mean()}
            if mask.any():
                row.update(ns_err_acc=ns_err[mask].mean(), ns_gap_acc=ns_gap[mask].mean(),
                           r_err_acc=r_err[mask].mean())
            for name, value in row.items():
                stats[name][i, j] = value
    order, params = np.arange(k), np.arange(k, dtype=float)
    print(f"WalkerParam: reward threshold {cfg.distill.reward_threshold}, next-state threshold "
          f"{cfg.distill.next_state_threshold}; {args.transitions} transitions per task")
    for name, title in [("accepted", "fraction accepted"),
                        ("ns_err", "|relabelled - true s'_i|, mean over dims, all"),
                        ("ns_gap", "|s'_j - true s'_i| (keeping j's own s'), all"),
                        ("ns_err_acc", "|relabelled - true s'_i|, accepted"),
                        ("r_err", "|relabelled - true r_i|, all"),
                        ("r_gap", "|r_j - true r_i| (keeping j's own r), all")]:
        print(table(title, stats[name], params, order))
    off = ~np.eye(k, dtype=bool)
    mean = {name: np.nanmean(value[off]) for name, value in stats.items()}
    diag = {name: np.diag(stats[name]).mean() for name in ("ns_err", "ns_gap", "r_err")}
    print(f"own task (diagonal): s' error {diag['ns_err']:.4f}, simulator vs the data's s' "
          f"{diag['ns_gap']:.4f}, r error {diag['r_err']:.4f}")
    print(f"summary, other tasks: accepted {mean['accepted']:.3f}; s' error {mean['ns_err']:.4f} "
          f"(accepted {mean['ns_err_acc']:.4f}) vs gap {mean['ns_gap']:.4f} (accepted "
          f"{mean['ns_gap_acc']:.4f}); r error {mean['r_err']:.4f} (accepted "
          f"{mean['r_err_acc']:.4f}) vs gap {mean['r_gap']:.4f}")


def table(title: str, values: np.ndarray, params: np.ndarray, order: np.ndarray) -> str:
    head = "ensemble \\ data " + " ".join(f"{params[j]:6.2f}" for j in order)
    rows = [f"{params[i]:16.2f} " + " ".join(f"{values[i, j]:6.2f}" for j in order) for i in order]
    return "\n".join([title, head, *rows])


def reward_report(algo, batches, cfg, args, rng) -> None:
    """Acceptance per pair; on HalfCheetahVel also the relabelled reward's error."""
    params = np.array([float(np.ravel(b.metadata["task"])[0]) for b in batches])
    order, k = np.argsort(params), len(batches)
    accepted, error, error_accepted = (np.full((k, k), np.nan) for _ in range(3))
    cheetah = args.distribution == "HalfCheetahVel"
    if cheetah:
        env = make_env(args.distribution, task=float(params[0])).unwrapped
        dt, ctrl = env.dt, env._ctrl_cost_weight
    for j, b in enumerate(batches):
        idx = torch.as_tensor(rng.choice(len(b), min(args.transitions, len(b)), replace=False))
        obs, act, nxt = b.obs[idx], b.action[idx], b.next_obs[idx]
        reward, _, ok = algo.relabeller(obs, act, nxt, cfg.distill.reward_threshold,
                                        cfg.distill.next_state_threshold)
        accepted[:, j] = ok.float().mean(1).numpy()
        if cheetah:
            a = act.numpy()
            v = cheetah_velocity(obs.numpy(), a, b.reward[idx, 0].numpy(), nxt.numpy(), params[j],
                                 dt, ctrl)
            for i in range(k):
                err = np.abs(reward[i, :, 0].numpy() + np.abs(v - params[i]) + ctrl * np.square(a).sum(-1))
                error[i, j] = err.mean()
                mask = ok[i].numpy()
                error_accepted[i, j] = err[mask].mean() if mask.any() else np.nan
    print(f"{args.distribution}, {cfg.teachers.reward_ensemble}; threshold {cfg.distill.reward_threshold}")
    print(table("fraction accepted", accepted, params, order))
    if cheetah:
        print(table("|relabelled - true reward|, all", error, params, order))
        print(table("|relabelled - true reward|, accepted", error_accepted, params, order))
        off = ~np.eye(k, dtype=bool)
        print(f"summary: own-task error {np.diag(error).mean():.3f}; other tasks accepted "
              f"{accepted[off].mean():.2f}, their error {np.nanmean(error_accepted[off]):.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True, help="workspace with stages 0-1 (made if missing)")
    parser.add_argument("--preset", default="quickstart")
    parser.add_argument("--distribution", default="HalfCheetahVel")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--transitions", type=int, default=2000, help="per task")
    parser.add_argument("--threads", type=int, default=2, help="for the timing")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg, _, algo = workspace_algorithm(args.root, args.preset, args.distribution, args.set)
    batches = algo.batches.batches
    rng = np.random.default_rng(0)
    if args.distribution == "WalkerParam":
        walker_report(algo, batches, cfg, args, rng)
    else:
        reward_report(algo, batches, cfg, args, rng)
    k = len(batches)
    torch.set_num_threads(args.threads)
    n = k * cfg.distill.context_size  # one step's contexts, every task's
    obs, act = torch.cat([b.obs[:cfg.distill.context_size] for b in batches]), \
        torch.cat([b.action[:cfg.distill.context_size] for b in batches])
    seconds = median_time(lambda: algo.relabeller(obs, act, obs, cfg.distill.reward_threshold,
                                                  cfg.distill.next_state_threshold), runs=30, warmup=3)
    print(f"relabelling one step's {n} context transitions by {k} ensembles: "
          f"{seconds * 1e3:.1f} ms (median, {args.threads} threads)")


if __name__ == "__main__":
    main()
