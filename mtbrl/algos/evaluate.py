"""Alg. 5: evaluation of a task-inferring policy on unseen tasks.

Per task: `episodes` episodes; the first with z drawn from the prior N(0, I), every later one
with z drawn from the posterior of all transitions collected so far on that task (the context
accumulates). The reported return is the mean of episodes `report_from`..`episodes` (3-5 in the
paper: the first two are not counted), and every episode's return is kept. The rollout side
(context, z draws) is on the CPU; a policy moves what it reads to its own device.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from mtbrl.algos.policy import ContextPolicy


@dataclass
class TaskEvaluation:
    episode_returns: list[float]
    reported_return: float
    context_sizes: list[int] = field(default_factory=list)


@dataclass
class Episode:
    total: float
    transitions: list[np.ndarray]  # (s, a, r, s') rows: the context layout
    infos: list[dict]


def run_episode(policy: ContextPolicy, env: gym.Env, z: torch.Tensor, seed: int) -> Episode:
    """One episode acting with z fixed, from `env.reset(seed=seed)`."""
    obs, _ = env.reset(seed=seed)
    done, total, transitions, infos = False, 0.0, [], []
    while not done:
        action = policy.act(obs, z)
        next_obs, reward, terminated, truncated, info = env.step(action)
        transitions.append(np.concatenate([obs, action, [reward], next_obs]).astype(np.float32))
        infos.append(info)
        total += float(reward)
        obs, done = next_obs, terminated or truncated
    return Episode(total, transitions, infos)


def evaluate_task(policy: ContextPolicy, env: gym.Env, episodes: int = 5, report_from: int = 3,
                  seed: int = 0) -> TaskEvaluation:
    """Alg. 5 on one task. `policy.infer(context)` of an empty context must give the prior."""
    generator = torch.Generator("cpu").manual_seed(seed)
    torch.manual_seed(seed)  # candidate-action noise inside `act`
    transitions: list[np.ndarray] = []
    returns, sizes = [], []
    for episode in range(episodes):
        context = torch.as_tensor(np.stack(transitions), dtype=torch.float32, device="cpu") \
            if transitions else torch.zeros(0, 0, device="cpu")
        posterior = policy.infer(context)
        z = posterior.sample(generator)
        sizes.append(len(transitions))
        played = run_episode(policy, env, z, seed + episode)
        transitions += played.transitions
        returns.append(played.total)
    reported = float(np.mean(returns[report_from - 1:]))
    return TaskEvaluation(returns, reported, sizes)


class FixedZPolicy(nn.Module):
    """A policy whose task inference is replaced by a given z: `infer` returns a Gaussian of zero
    variance at `z` whatever the context, so every episode of Alg. 5 acts with `z` (its draws
    from the generator still happen, the episodes' seeds are unchanged). With `z` None, the prior
    mean (0): the 'no task inference' reference of the evaluation table. With `z` the posterior
    mean of a task's own batch: the student as good as inference on that data can make it
    (`bench/test_task_z.py`)."""

    def __init__(self, policy: ContextPolicy, z: torch.Tensor | None = None):
        super().__init__()
        self.policy = policy
        self.z = None if z is None else torch.as_tensor(z, dtype=torch.float32, device="cpu").detach()

    def infer(self, context: torch.Tensor):
        prior = self.policy.infer(torch.zeros(0, 0, device="cpu"))
        if self.z is None:
            mean = torch.zeros_like(prior.mean)
        else:
            mean = self.z.to(prior.mean).expand_as(prior.mean).clone()
        return type(prior)(mean, torch.zeros_like(prior.var))

    def act(self, obs: np.ndarray, z: torch.Tensor) -> np.ndarray:
        return self.policy.act(obs, z)


class PriorMeanPolicy(FixedZPolicy):
    """A policy with task inference switched off: z is always the prior mean (0), whatever the
    context (the 'no task inference' reference of the evaluation table)."""

    def __init__(self, policy: ContextPolicy):
        super().__init__(policy, None)
