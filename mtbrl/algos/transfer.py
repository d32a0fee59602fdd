"""Alg. 8-9 and appendix J: SAC on an unseen task, started from the multi-task policy.

Alg. 8 collects transitions with the multi-task policy (its context accumulating as in Alg. 5),
infers z from them and fits the policy's pre-tanh Gaussian to the actions by maximum likelihood
(line 5). Alg. 9 then runs SAC with both critics initialised from Q_D(., ., z), trained on
different mini-batches, and a target policy that the acting policy is replaced by after each
update (SPEC.md's convention), its first gradient step after `warmup_steps` transitions of the
acting policy (the official runs' 10K). The references: SAC from scratch with the same network
sizes, and the "SAC variant" of J.2 (identically initialised critics on different mini-batches,
a target policy, no transfer).
"""

from __future__ import annotations

import dataclasses
import time

import gymnasium as gym
import numpy as np
import torch

from mtbrl.algos.online import ReplayBuffer, rollout, run_sac
from mtbrl.algos.policy import Students
from mtbrl.algos.sac import SAC
from mtbrl.config import TransferConfig
from mtbrl.nets import adam

METHODS = ("mbml_init", "sac_scratch", "sac_variant")
# What a curve measures beyond its settings; raised when that changes, so that the curve cache
# (pipeline/transfer_job.py's curve_key reads it) does not hand back curves of the old code.
# 2: evaluations on their own env (seed * 10 + 1), not on the training env mid-episode.
# 3: imitation by the Gaussian likelihood of the raw action (Alg. 8 line 5), not of atanh(a).
CURVE_VERSION = 3


def collect_with_policy(policy: Students, env: gym.Env, n: int, seed: int):
    """Alg. 8 line 1: n transitions of the multi-task policy; z = the posterior mean of them all.
    What it returns is on the CPU (where the rollouts are)."""
    rows: list[np.ndarray] = []
    obs_dim = env.observation_space.shape[0]
    generator = torch.Generator("cpu").manual_seed(seed)
    episode = 0
    while len(rows) < n:
        context = torch.as_tensor(np.stack(rows), device="cpu")[:, :-1] if rows \
            else torch.zeros(0, 0, device="cpu")
        z = policy.infer(context).sample(generator)
        obs, _ = env.reset(seed=seed + episode)
        done = False
        while not done and len(rows) < n:
            action = policy.act(obs, z)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            rows.append(np.concatenate([obs, action, [reward], next_obs, [terminated]]).astype(np.float32))
            obs, done = next_obs, terminated or truncated
        episode += 1
    data = torch.as_tensor(np.stack(rows), device="cpu")
    z = policy.infer(data[:, :-1]).mean.cpu()
    act_dim = data.shape[1] - 2 * obs_dim - 2
    return data[:, :obs_dim], data[:, obs_dim:obs_dim + act_dim], z


def imitate(agent: SAC, obs: torch.Tensor, actions: torch.Tensor, steps: int, batch_size: int,
            generator: torch.Generator) -> list[float]:
    """Alg. 8 lines 2-7: maximise the Gaussian log-likelihood of the collected actions under
    the policy's pre-tanh (mu_s, Sigma_s) (line 5; `gaussian_log_likelihood`); returns the NLL
    curve. The data moves to the agent's device once; indices are drawn on the generator's (CPU)."""
    opt = adam(agent.policy.parameters(), agent.cfg.lr)
    obs, actions = obs.to(agent.device), actions.to(agent.device)
    curve = []
    for _ in range(steps):
        index = torch.randint(len(obs), (batch_size,), generator=generator,
                              device=generator.device).to(agent.device)
        nll = -agent.policy.gaussian_log_likelihood(obs[index], actions[index]).mean()
        opt.zero_grad(set_to_none=True)
        nll.backward()
        opt.step()
        curve.append(nll.item())
    if agent.policy_target is not None:
        agent.policy_target.load_state_dict(agent.policy.state_dict())  # Alg. 9 line 1
    return curve


def method_sac_config(method: str, cfg: TransferConfig, q_hidden: tuple[int, ...]):
    """The SAC settings `method` runs with (what its learning curve depends on)."""
    if method not in METHODS:
        raise ValueError(f"transfer method must be one of {METHODS}, got {method!r}")
    sac_cfg = dataclasses.replace(cfg.sac, q_hidden=q_hidden)
    if method == "sac_scratch":  # the reference SAC: distinct critics on one mini-batch
        sac_cfg = dataclasses.replace(sac_cfg, separate_critic_batches=False, policy_target_rate=None)
    return sac_cfg


def make_agent(method: str, obs_dim: int, act_dim: int, max_action: float, cfg: TransferConfig,
               q_hidden: tuple[int, ...], students: Students | None = None,
               z: torch.Tensor | None = None, device: torch.device | str = "cpu") -> SAC:
    """The SAC of one transfer method, critics of the size of Q_D in every method (C.5)."""
    sac_cfg = method_sac_config(method, cfg, q_hidden)
    if method == "mbml_init":
        agent = SAC(obs_dim, act_dim, max_action, sac_cfg, critic_extra=z, device=device)
        agent.load_critics(students.raw_value_net())
        return agent
    return SAC(obs_dim, act_dim, max_action, sac_cfg, device=device)


def transfer_run(method: str, env: gym.Env, cfg: TransferConfig, q_hidden: tuple[int, ...],
                 seed: int, students: Students | None = None,
                 device: torch.device | str = "cpu", *, eval_env: gym.Env,
                 buffer: ReplayBuffer | None = None) -> dict:
    """One learning curve: return (deterministic policy) against environment steps of SAC on
    `device` (the multi-task policy acts where it is, the CPU after stage 2).

    SAC interacts with `env` only; the evaluations run on `eval_env`, a second env of the same
    task, seeded once with seed * 10 + 1 as the official code's (an evaluation on `env` would cut
    the training episode it interrupts). `buffer`: the replay buffer to fill (a fresh one by
    default)."""
    torch.manual_seed(seed)
    generator = torch.Generator("cpu").manual_seed(seed)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    max_action = float(env.action_space.high[0])
    extra = {}
    z = None
    if method == "mbml_init":
        obs, actions, z = collect_with_policy(students, env, cfg.imitation_transitions, seed)
    agent = make_agent(method, obs_dim, act_dim, max_action, cfg, q_hidden, students, z, device)
    if method == "mbml_init":
        extra["imitation_nll"] = imitate(agent, obs, actions, cfg.imitation_steps,
                                         cfg.sac.batch_size, generator)[-1]
    curve_steps, curve_returns, curve_wall = [], [], []
    start = time.time()

    def evaluate(step: int) -> None:
        if step % cfg.eval_every == 0 or step == 0:
            ret = rollout(eval_env, lambda o: agent.act(o, deterministic=True), cfg.eval_episodes)
            curve_steps.append(step)
            curve_returns.append(float(np.mean(ret)))
            curve_wall.append(time.time() - start)

    eval_env.reset(seed=seed * 10 + 1)  # later resets continue its generator
    eval_env.action_space.seed(seed * 10 + 1)
    evaluate(0)
    random_steps = 0 if method == "mbml_init" else cfg.random_steps
    buffer = ReplayBuffer(cfg.env_steps, obs_dim, act_dim) if buffer is None else buffer
    run_sac([env], agent, [buffer], cfg.env_steps, random_steps, 1, cfg.sac.batch_size,
            seeds=[seed], on_step=evaluate, generator=generator, warmup_steps=cfg.warmup_steps)
    return {"method": method, "env_steps": curve_steps, "returns": curve_returns, "wall_s": curve_wall,
            "pre_training_env_steps": cfg.imitation_transitions if method == "mbml_init" else 0,
            **extra}
