"""Online interaction: the replay buffer and the SAC loop shared by Stage 0 and transfer (Alg. 9)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import gymnasium as gym
import numpy as np
import torch

from mtbrl.data import Transitions
from mtbrl.envs.state import env_state, restore_env_state


class ReplayBuffer:
    """Every transition in collection order (the paper's batch is the buffer's first N rows)."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int):
        self.capacity = capacity
        self.size = 0
        self.columns = {
            "task_index": np.zeros(capacity, np.int32), "episode": np.zeros(capacity, np.int32),
            "step": np.zeros(capacity, np.int32), "obs": np.zeros((capacity, obs_dim), np.float32),
            "action": np.zeros((capacity, act_dim), np.float32),
            "reward": np.zeros(capacity, np.float32),
            "next_obs": np.zeros((capacity, obs_dim), np.float32),
            "terminal": np.zeros(capacity, np.bool_), "truncated": np.zeros(capacity, np.bool_),
        }

    def add(self, **row) -> None:
        if self.size >= self.capacity:
            raise IndexError(f"replay buffer is full ({self.capacity} transitions)")
        for name, value in row.items():
            self.columns[name][self.size] = value
        self.size += 1

    def extend(self, rows: dict[str, np.ndarray]) -> None:
        """Append rows given column by column (what `arrays(hi, start=lo)` returned)."""
        n = len(rows["reward"])
        if self.size + n > self.capacity:
            raise IndexError(f"replay buffer is full ({self.capacity} transitions)")
        for name, values in self.columns.items():
            values[self.size:self.size + n] = rows[name]
        self.size += n

    def sample(self, n: int, generator: torch.Generator | None = None) -> Transitions:
        """n rows drawn uniformly, as CPU tensors (an agent moves them to its device)."""
        index = torch.randint(self.size, (n,), generator=generator, device="cpu").numpy()
        c = self.columns
        return Transitions(torch.from_numpy(c["obs"][index]), torch.from_numpy(c["action"][index]),
                           torch.from_numpy(c["reward"][index, None]),
                           torch.from_numpy(c["next_obs"][index]),
                           torch.from_numpy(c["terminal"][index, None].astype(np.float32)))

    def arrays(self, n: int | None = None, start: int = 0) -> dict[str, np.ndarray]:
        """Rows start..n-1 (by default the first n, all by default) of every column, as the task
        batch schema wants."""
        n = self.size if n is None else min(n, self.size)
        return {name: values[start:n].copy() for name, values in self.columns.items()}


@dataclass
class EpisodeLog:
    """Per-episode return, length, and the mean of every numeric `info` term."""

    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    end_steps: list[int] = field(default_factory=list)
    info_means: list[dict[str, float]] = field(default_factory=list)


def rollout(env: gym.Env, policy: Callable[[np.ndarray], np.ndarray], episodes: int,
            seed: int | None = None) -> list[float]:
    """Returns of `episodes` episodes of `policy` (no learning)."""
    returns = []
    for e in range(episodes):
        obs, _ = env.reset(seed=None if seed is None else seed + e)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns


def run_sac(envs: list[gym.Env], agent, buffers: list[ReplayBuffer], steps: int,
            random_steps: int, updates_per_step: int, batch_size: int, seeds: list[int],
            task_indices: list[int] | None = None,
            on_episode: Callable[[int, EpisodeLog], None] | None = None,
            on_step: Callable[[int], None] | None = None,
            generator: torch.Generator | None = None, warmup_steps: int = 0,
            checkpoint_every: int = 0, on_checkpoint: Callable[[dict], None] | None = None,
            resume: dict | None = None) -> list[EpisodeLog]:
    """Interact for `steps` steps in each of the M envs, storing every transition in its own
    buffer and updating the M-member `agent` from them (member m learns from buffer m only).

    Random actions for the first `random_steps` steps, then the agent's stochastic policy with
    `updates_per_step` gradient steps per environment step (SPEC.md Stage 0; Alg. 9 for transfer).
    No update before buffer 0 holds `warmup_steps` transitions (rlkit's
    min_num_steps_before_training, which transfer sets) and a mini-batch's worth.
    `on_episode(m, log)` after every finished episode, `on_step(t)` after each step t = 1..steps.

    Every `checkpoint_every` steps (0: never) `on_checkpoint(loop_state)` gets the loop's own
    state: the step, the current observations and episodes, the logs, every env's state and the
    mini-batch generator. With the agent's, the buffers' and the global generators' state saved
    beside it, `run_sac(..., resume=loop_state)` on an agent, buffers and generators restored
    from them and envs made as before goes on exactly as the uninterrupted run would have.
    """
    m_envs = len(envs)
    task_indices = task_indices or list(range(m_envs))
    if resume is None:
        first = 0
        logs = [EpisodeLog() for _ in envs]
        obs = []
        for env, seed in zip(envs, seeds):
            env.action_space.seed(seed)
            obs.append(env.reset(seed=seed)[0])
        episode, t_ep, ep_return = [0] * m_envs, [0] * m_envs, [0.0] * m_envs
        sums: list[dict] = [{} for _ in envs]
    else:
        first, obs = resume["t"], [np.array(o) for o in resume["obs"]]
        episode, t_ep, ep_return = list(resume["episode"]), list(resume["t_ep"]), list(resume["ep_return"])
        sums, logs = [dict(x) for x in resume["sums"]], [EpisodeLog(**log) for log in resume["logs"]]
        for env, state in zip(envs, resume["envs"], strict=True):
            restore_env_state(env, state)
        if generator is not None:
            generator.set_state(resume["generator"])
    second = agent.cfg.separate_critic_batches
    for t in range(first, steps):
        actions = ([env.action_space.sample() for env in envs] if t < random_steps
                   else agent.act(np.stack(obs)))
        for m, env in enumerate(envs):
            next_obs, reward, terminated, truncated, info = env.step(actions[m])
            buffers[m].add(task_index=task_indices[m], episode=episode[m], step=t_ep[m], obs=obs[m],
                           action=actions[m], reward=reward, next_obs=next_obs,
                           terminal=terminated, truncated=truncated)
            ep_return[m] += float(reward)
            for key, value in info.items():
                if isinstance(value, (int, float, np.floating)) and not isinstance(value, bool):
                    sums[m][key] = sums[m].get(key, 0.0) + float(value)
            t_ep[m] += 1
            obs[m] = next_obs
            if terminated or truncated:
                log = logs[m]
                log.returns.append(ep_return[m])
                log.lengths.append(t_ep[m])
                log.end_steps.append(t + 1)
                log.info_means.append({k: v / t_ep[m] for k, v in sums[m].items()})
                if on_episode is not None:
                    on_episode(m, log)
                episode[m], t_ep[m], ep_return[m], sums[m] = episode[m] + 1, 0, 0.0, {}
                obs[m] = env.reset()[0]
        if t >= random_steps and buffers[0].size >= max(batch_size, warmup_steps):
            for _ in range(updates_per_step):
                batch2 = _stacked_sample(buffers, batch_size, generator) if second else None
                agent.update(_stacked_sample(buffers, batch_size, generator), batch2)
        if on_step is not None:
            on_step(t + 1)
        if on_checkpoint is not None and checkpoint_every and (t + 1) % checkpoint_every == 0 \
                and t + 1 < steps:
            on_checkpoint({
                "t": t + 1, "obs": [np.array(o) for o in obs], "episode": list(episode),
                "t_ep": list(t_ep), "ep_return": list(ep_return), "sums": [dict(x) for x in sums],
                "logs": [asdict(log) for log in logs], "envs": [env_state(env) for env in envs],
                "generator": None if generator is None else generator.get_state()})
    return logs


def _stacked_sample(buffers: list[ReplayBuffer], n: int, generator) -> Transitions:
    """(M, n, .): n transitions from each member's own buffer."""
    parts = [b.sample(n, generator) for b in buffers]
    return Transitions(*(torch.stack(p) for p in zip(*parts)))
