"""Is WalkerParam's relabelling harmed by the next-state and reward ensembles, or by the method
at this scale? Stage 2 of the full model (or `no_triplet`) with the ensembles' relabelled values
replaced by the truth: every transition (s, a) of task j stepped in task i's simulator (issue 15).

    python bench/oracle_relabel.py --root WORKSPACE [--accept ensemble|all]
        [--method full|no_triplet] [--seed 0] [--preset quickstart] [--set KEY=VALUE ...]

WalkerParam's observation is the whole state but the x position, on which the dynamics do not
depend, so task i's next state and reward of every stored transition of every task j follow
exactly from MuJoCo (mujoco.rollout, the env's frame skip, its observation and reward). They are
computed once per workspace (ORACLE_FILE under the stage-0 folder, written to a temporary name
and renamed). A transition whose observation holds a velocity at the clip (|v| = 10) has no exact
state and is never accepted. `--accept ensemble` keeps the ensembles' acceptance (Alg. 3's
thresholds; only the values change), `all` accepts every other transition.

The run is the pipeline's own stage 2 (in this process: `run_stage2(in_process=True)`), with the
method's relabeller swapped for the oracle, in the folder
WORKSPACE/runs/WalkerParam/oracle-ACCEPT-METHOD-seedN-DIGEST (after "oracle-ACCEPT-", the name of
the method's own run with the same settings; rerunning resumes it);
`mtbrl evaluate RUN --draws 10` evaluates it as any run.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import mujoco
import numpy as np
import torch
from mujoco import rollout
from torch import nn

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mtbrl.envs import make_env  # noqa: E402

ORACLE_FILE = "walker_oracle.npz"
N_POS, CLIP = 8, 10.0  # observation = qpos[1:] (8), clip(qvel, -10, 10) (9)


def exact_states(obs: np.ndarray) -> np.ndarray:
    """Which observations hold the whole state: no velocity at the clip (|v| = 10)."""
    return (np.abs(obs[..., N_POS:]) < CLIP - 1e-6).all(-1)


def simulate(task, obs: np.ndarray, action: np.ndarray, threads: int = 2,
             chunk: int = 50_000) -> tuple[np.ndarray, np.ndarray]:
    """Task `task`'s (s', r) of each (s, a): (M, 17), (M,), by mujoco.rollout over the frame skip."""
    env = make_env("WalkerParam", task=task).unwrapped
    env.reset(seed=0)
    model, skip, dt = env.model, env.frame_skip, env.dt
    m = len(obs)
    state = np.zeros((m, mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    state[:, 2:1 + model.nq] = obs[:, :N_POS]  # [time, x = 0, qpos[1:], qvel]
    state[:, 1 + model.nq:] = obs[:, N_POS:]
    control = np.repeat(action[:, None, :].astype(np.float64), skip, axis=1)
    datas = [mujoco.MjData(model) for _ in range(threads)]
    final = np.concatenate([rollout.rollout(model, datas, state[n:n + chunk],
                                            control[n:n + chunk])[0][:, -1]
                            for n in range(0, m, chunk)])
    qpos, qvel = final[:, 1:1 + model.nq], final[:, 1 + model.nq:]
    nxt = np.concatenate([qpos[:, 1:], np.clip(qvel, -CLIP, CLIP)], axis=1)
    ctrl_cost = env._ctrl_cost_weight * np.square(action.astype(np.float64)).sum(-1)
    reward = qpos[:, 0] / dt + 1.0 - ctrl_cost
    return nxt, reward


def oracle_tables(batches, path: Path) -> dict[str, np.ndarray]:
    """next (K_i, N, 17), reward (K_i, N), exact (N,) over the K tasks' concatenated batches."""
    if path.exists():
        with np.load(path) as f:
            return dict(f)
    obs = np.concatenate([b.obs.numpy() for b in batches]).astype(np.float64)
    act = np.concatenate([b.action.numpy() for b in batches])
    tasks = [b.metadata["task"] for b in batches]
    exact = exact_states(obs)
    tables = {"next": np.zeros((len(tasks), *obs.shape), np.float32),  # 0 where never accepted
              "reward": np.zeros((len(tasks), len(obs)), np.float32), "exact": exact}
    for i, task in enumerate(tasks):  # only the exact states: the others are never accepted
        tables["next"][i, exact], tables["reward"][i, exact] = simulate(task, obs[exact], act[exact])
        print(f"simulated task {i}'s next states and rewards of {exact.sum()} transitions", flush=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **tables)
    os.replace(tmp, path)
    return tables


class OracleRelabeller(nn.Module):
    """Relabeller's contract (obs, action, next_obs, thresholds) -> (reward, next, accepted),
    answered from the simulated tables; a transition is found by its (s, a) bytes."""

    def __init__(self, ensembles: nn.Module, batches, tables: dict, accept: str):
        super().__init__()
        self.ensembles, self.accept = ensembles, accept
        keys = np.concatenate([torch.cat([b.obs, b.action], -1).numpy() for b in batches])
        self.index = {row.tobytes(): n for n, row in enumerate(keys)}
        self.next = torch.as_tensor(tables["next"])
        self.reward = torch.as_tensor(tables["reward"])
        self.exact = torch.as_tensor(tables["exact"])

    @torch.no_grad()
    def forward(self, obs, action, next_obs, reward_threshold, next_state_threshold=None):
        rows = torch.cat([obs, action], -1).cpu().numpy()
        idx = torch.as_tensor([self.index[row.tobytes()] for row in rows])
        accepted = self.exact[idx].expand(len(self.next), -1).clone()
        if self.accept == "ensemble":
            accepted &= self.ensembles(obs, action, next_obs, reward_threshold,
                                       next_state_threshold)[2].cpu()
        device = obs.device
        return (self.reward[:, idx, None].to(device), self.next[:, idx].to(device),
                accepted.to(device))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True, help="workspace with WalkerParam's stages 0-1")
    parser.add_argument("--preset", default="quickstart")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--accept", choices=["ensemble", "all"], default="ensemble")
    parser.add_argument("--seed", type=int, default=0, help="stage-2 seed")
    parser.add_argument("--method", default="full", choices=["full", "no_triplet"],
                        help="a relabelling variant (no_triplet: the relabelled contexts alone)")
    parser.add_argument("--check", action="store_true",
                        help="only build the tables and print how far the truth is from the data")
    args = parser.parse_args()
    from mtbrl.cli import apply_sets
    from mtbrl.config import load_preset
    from mtbrl.pipeline import stage2
    from mtbrl.pipeline.stages import ensure_stages
    from mtbrl.pipeline.train_job import run_stage2

    cfg = apply_sets(load_preset(args.preset, "WalkerParam", method=args.method, seed=args.seed),
                     args.set)
    root = Path(args.root).absolute()
    stages = ensure_stages(cfg, root, show=False)
    build = stage2.BUILDERS[args.method]
    holder = {}

    def with_oracle(x):
        algo = build(x)
        batches = algo.batches.batches
        if "tables" not in holder:
            holder["tables"] = oracle_tables(batches, Path(stages.data_dir) / ORACLE_FILE)
        algo.relabeller = OracleRelabeller(algo.relabeller, batches, holder["tables"], args.accept)
        return algo

    stage2.BUILDERS[args.method] = with_oracle
    if args.check:
        keys = [s["keys"] for s in stages.teachers]
        algo = stage2.build_algorithm(cfg, root, stages.data_dir, keys, list(range(len(keys))))
        t, b = holder["tables"], algo.batches.batches
        own = np.concatenate([x.next_obs.numpy() for x in b])
        sizes = np.cumsum([0] + [len(x) for x in b])
        diag = np.concatenate([t["next"][i, sizes[i]:sizes[i + 1]] for i in range(len(b))])
        exact = t["exact"]
        error = np.abs(diag - own)[exact]
        print(f"exact states {exact.mean():.3f}; own task's simulated s' vs the data's: "
              f"{error.mean():.2e} (mean abs), max {error.max():.2e}")
        return
    from mtbrl.cli import run_dir_for

    own = run_dir_for(root, cfg)  # METHOD-seedN-DIGEST: the same settings, the same folder
    run_dir = own.with_name(f"oracle-{args.accept}-{own.name}")
    rows = run_stage2(cfg, root, run_dir, stages, in_process=True)
    final = [r for r in rows if r["task_index"] >= 0]
    last = max(r["epoch"] for r in final)
    final = [r for r in final if r["epoch"] == last]
    print(f"{args.method} with oracle relabelling ({args.accept} acceptance) on WalkerParam: "
          f"mean test return {final[0]['mean_return']:.1f} over {len(final)} test tasks; results in {run_dir}")


if __name__ == "__main__":
    main()
