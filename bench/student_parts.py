"""Which part of the distilled policy keeps it from acting as its teachers do? Trains the full
model in-process as stage 2 does and, at each of --at, drives training tasks with every mix of
G (candidates), xi (perturbation) and Q (the choice among candidates) taken from the student
(S) or from the task's own teacher (T), z the posterior mean of 256 of the task's transitions
(the task known, as Alg. 5's later episodes approach). GSxiSQS is the student, GTxiTQT the
teacher. A diagnostic of docs/benchmarks.md (issue 14).

    python bench/student_parts.py --root WORKSPACE [--at 2000,4000] [--tasks 4,8]
        [--episodes 2] [--set distill.standardise=true] [--run RUN_DIR]

With --run, the policy of a finished run folder (config.yaml, policy.pt) is scored instead.
With --fit, each task's distillation errors are printed before its returns: Eq. 15's
||G_T(s, nu) - G_D(s, nu, z)||^2 and Eq. 16's xi error on 1,024 of the task's states (z the
posterior mean, nu shared), beside the teacher's own spread of candidates over nu (the scale of
a candidate's difference), and the student's G error against the nearest other teacher.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import workspace_algorithm  # noqa: E402

from mtbrl.algos.bcq import select_action  # noqa: E402
from mtbrl.algos.online import rollout  # noqa: E402
from mtbrl.config import to_dict  # noqa: E402
from mtbrl.data import TaskStreams  # noqa: E402
from mtbrl.envs import make_env, task_set  # noqa: E402
from mtbrl.pipeline.artifacts import ArtifactStore  # noqa: E402
from mtbrl.pipeline.stage2 import load_bcq  # noqa: E402
from mtbrl.pipeline.train_job import load_policy  # noqa: E402


def mixed_parts(student, teacher, z, mix: str):
    """(q1, sample, perturb) of Eq. 17 with G, xi, Q from the student or the teacher (mix 'STS')."""
    zz = lambda c: z.expand(*c.shape[:-1], -1)  # noqa: E731

    def sample(c):
        if mix[0] == "T":
            return teacher.vae.sample(c)
        nu = torch.randn(*c.shape[:-1], student.nu_dim).clamp(-0.5, 0.5)
        return student.generate(c, nu, zz(c))

    def perturb(c, a):
        if mix[1] == "T":
            return teacher.actor(c, a)
        return (a + student.phi * student.perturbation(c, a, zz(c))).clamp(-student.max_action,
                                                                          student.max_action)

    def q1(c, a):
        return teacher.q1(c, a) if mix[2] == "T" else student.value(c, a, zz(c))

    return q1, sample, perturb


@torch.no_grad()
def fit_errors(student, teacher, others, obs, z) -> str:
    """Per-state means over `obs` (N, d): G_D's and xi_D's squared errors against `teacher`, the
    teacher's candidate spread E||G_T(s, nu) - G_T(s, nu')||^2 / 2, and G_D against the nearest
    of `others` (index -> teacher)."""
    n, clip = obs.shape[0], teacher.vae.latent_clip
    nu = torch.randn(n, teacher.vae.latent_dim).clamp(-clip, clip)
    nu2 = torch.randn(n, teacher.vae.latent_dim).clamp(-clip, clip)
    zz = z.expand(n, -1)
    a_t = teacher.vae.decode(obs, nu).reshape(n, -1)
    a_s = student.generate(obs, nu, zz).reshape(n, -1)
    spread = (a_t - teacher.vae.decode(obs, nu2).reshape(n, -1)).square().sum(-1).mean() / 2
    xi_t = teacher.actor.unscaled(obs, a_t).reshape(n, -1)
    xi_s = student.perturbation(obs, a_t, zz).reshape(n, -1)
    g_err = (a_t - a_s).square().sum(-1).mean()
    near = min((((a_s - o.vae.decode(obs, nu).reshape(n, -1)).square().sum(-1).mean().item(), j)
                for j, o in others.items()), default=None)
    near = f"; nearest other teacher {near[1]}: {near[0]:.3f}" if near else ""
    return (f"G error {g_err:.3f} (teacher's spread {spread:.3f}{near}), "
            f"xi error {(xi_t - xi_s).square().sum(-1).mean():.3f}")


def task_label(task) -> str:
    """A task's parameter in two decimals (a velocity, a direction, a goal or a dict of them)."""
    if isinstance(task, dict):
        return ", ".join(f"{k} {task_label(v)}" for k, v in task.items())
    if isinstance(task, (list, tuple)):
        return "(" + ", ".join(task_label(v) for v in task) + ")"
    return f"{task:.2f}" if isinstance(task, float) else str(task)


def mean_return(env, parts, n: int, episodes: int) -> float:
    @torch.no_grad()
    def act(obs):
        cond = torch.as_tensor(obs, dtype=torch.float32).reshape(1, 1, -1)
        return select_action(*parts, cond, n).reshape(-1).numpy()

    torch.manual_seed(0)
    return float(np.mean(rollout(env, act, episodes, seed=0)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True, help="workspace with stages 0-1 of the preset")
    parser.add_argument("--preset", default="quickstart")
    parser.add_argument("--distribution", default="HalfCheetahVel")
    parser.add_argument("--at", default="2000,4000", help="training steps to score at")
    parser.add_argument("--tasks", default="4,8", help="training-task indices")
    parser.add_argument("--episodes", type=int, default=2, help="per mix; 0: no returns (--fit)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--run", help="score a finished run folder's policy instead of training")
    parser.add_argument("--fit", action="store_true", help="print each task's distillation errors")
    args = parser.parse_args()
    if args.episodes < 0 or (args.episodes == 0 and not args.fit):
        parser.error("--episodes must be at least 1 (0 only with --fit)")
    torch.set_num_threads(1)
    cfg, keys, algo = workspace_algorithm(args.root, args.preset, args.distribution, args.set,
                                          method="full")
    k, at = len(keys), sorted(int(s) for s in args.at.split(","))
    tasks, store = task_set(args.distribution, "train"), ArtifactStore(args.root)
    indices = [int(t) for t in args.tasks.split(",")]
    teachers = {i: load_bcq(store, keys[i]["bcq"], cfg)
                for i in (range(k) if args.fit else indices)}
    held, n = TaskStreams(algo.batches, range(k), seed=7), cfg.teachers.bcq.n_candidates
    # --fit's states: the same at every --at step, and drawn apart from the streams z comes from
    states = TaskStreams(algo.batches, range(k), seed=8).sample(1024).obs.reshape(k, 1024, -1)

    def score(student, label: str) -> None:
        with torch.no_grad():
            z = student.encoder(held.sample(256).context().reshape(k, 256, -1)).mean
        print(label, flush=True)
        for i in indices:
            if args.fit:
                torch.manual_seed(1)
                print(f"  training task {i} ({task_label(tasks[i])}): " + fit_errors(
                    student, teachers[i], {j: t for j, t in teachers.items() if j != i},
                    states[i], z[i]), flush=True)
            if args.episodes == 0:
                continue
            env = make_env(args.distribution, task=tasks[i], horizon=cfg.evaluation.horizon,
                           **to_dict(cfg.env))
            row = [f"G{m[0]}xi{m[1]}Q{m[2]} "
                   f"{mean_return(env, mixed_parts(student, teachers[i], z[i], m), n, args.episodes):.0f}"
                   for m in ("".join(p) for p in itertools.product("ST", repeat=3))]
            print(f"  training task {i} ({tasks[i]}): " + ", ".join(row), flush=True)

    if args.run:
        score(load_policy(Path(args.run)), f"finished run {args.run}")
        return
    start = time.time()
    for step in range(1, at[-1] + 1):
        metrics = algo.train_step()
        if step not in at:
            continue
        student = algo.students.eval()
        score(student, f"step {step} ({time.time() - start:.0f} s): g_loss {metrics['g_loss']:.3f}, "
                       f"q_loss {metrics['q_loss']:.2f}, xi_loss {metrics['xi_loss']:.3f}")
        student.train()


if __name__ == "__main__":
    main()
