"""Stage 0's checkpoint inside one Ray task: a group of batched SACs saved every
`collect.checkpoint_every` steps, so a stopped collection goes on from its last checkpoint
instead of from step 0, and ends with the same files bit for bit as an uninterrupted one.

One folder per group, `<collection>/.partial/group_<first>-<last>/`:
- `rows_<lo>-<hi>.npz`: the transitions of steps lo..hi-1 of every task of the group. The buffers
  only grow, so each checkpoint writes only the rows added since the one before (the folder
  holds a second copy of the group's buffers until the group's files are written).
- `state.pt`: the SAC agent (networks, targets, optimisers, temperature), the interaction loop
  (`algos.online.run_sac`'s loop state: step, observations, episodes, logs, each env's MuJoCo
  data and generators), the global generators, the time spent so far, the chunk files it covers
  and the key of what it continues. Written after its chunk, each under a temporary name
  renamed into place, so a stop at any moment leaves the previous checkpoint whole.

The key holds what decides the data (distribution, tasks, group, seeds, collector and env
settings) and what decides the rounding of the run (device type, torch threads, the format of
this file): a checkpoint of another key, or one that cannot be read into this group's agent and
envs, is ignored with one line and replaced. The folder is removed once the group's files are
written, and by `run_collection` for any group whose files are all valid.
"""

from __future__ import annotations

import copy
import shutil
from pathlib import Path

import numpy as np

from mtbrl.algos.online import ReplayBuffer
from mtbrl.config import stable_hash
from mtbrl.envs.state import checked_mjdata
from mtbrl.fileio import atomic_path
from mtbrl.pipeline.artifacts import load_torch, save_torch
from mtbrl.pipeline.runtime import rng_state, set_rng_state

STATE_FILE = "state.pt"
FORMAT = 1  # of state.pt and its loop state; part of the key
LOOP_KEYS = ("t", "obs", "episode", "t_ep", "ep_return", "sums", "logs", "envs", "generator")


def group_dir(out_dir: str | Path, task_indices: list[int]) -> Path:
    """The checkpoint folder of the group of `task_indices` in collection folder `out_dir`."""
    return Path(out_dir) / ".partial" / f"group_{task_indices[0]:02d}-{task_indices[-1]:02d}"


def remove_group_dir(folder: str | Path) -> None:
    """Remove a group's checkpoint folder, and `.partial` once no group has one (another Ray
    task may be creating its own meanwhile: then `.partial` stays)."""
    folder = Path(folder)
    shutil.rmtree(folder, ignore_errors=True)
    try:
        folder.parent.rmdir()
    except OSError:  # not empty (another group's checkpoint), or already gone
        pass


class GroupCheckpoint:
    """Save and restore one group's collection; `key` is everything that decides what it makes
    and how it rounds (FORMAT is added here)."""

    def __init__(self, folder: str | Path, key: dict):
        self.folder, self.key = Path(folder), stable_hash({**key, "format": FORMAT})
        self.chunks: list[str] = []
        self.rows = 0

    def restore(self, agent, buffers: list[ReplayBuffer], envs: list) -> dict | None:
        """Load the checkpoint into `agent`, `buffers` (empty) and the global generators; return
        {"loop": loop state for `run_sac(resume=...)`, "elapsed_s": seconds spent before it},
        or None where there is none or it is unusable (another key, unreadable, or not this
        agent's or these envs'): its folder is then removed, with one line saying why, and the
        group starts at step 0 with `agent` and `buffers` as they were."""
        path = self.folder / STATE_FILE
        if not path.exists():
            return None
        before = copy.deepcopy(agent.state_dict())
        try:
            state = load_torch(path)
            if state.get("key") != self.key:
                raise ValueError("it was made with other settings, seeds, group or device")
            loop = state["loop"]
            missing = [k for k in LOOP_KEYS if k not in loop]
            if missing or len(loop["envs"]) != len(envs):
                raise ValueError(f"its loop state lacks {missing or 'the envs of this group'}")
            for env, env_state in zip(envs, loop["envs"]):
                checked_mjdata(env, env_state)
            for name in state["chunks"]:
                with np.load(self.folder / name) as chunk:
                    for m, buffer in enumerate(buffers):
                        buffer.extend({col: chunk[f"{m}.{col}"] for col in buffer.columns})
            if any(b.size != state["rows"] for b in buffers):
                raise ValueError(f"its chunks hold {buffers[0].size} rows, not {state['rows']}")
            agent.load_state_dict(state["agent"])
            rng = state["rng"]
        except Exception as exc:  # noqa: BLE001 - any unusable checkpoint means starting over
            agent.load_state_dict(before)
            for buffer in buffers:
                buffer.size = 0
            print(f"{self.folder}: not resuming from this checkpoint ({exc}); starting at step 0",
                  flush=True)
            remove_group_dir(self.folder)
            return None
        set_rng_state(rng)
        self.chunks, self.rows = list(state["chunks"]), state["rows"]
        return {"loop": loop, "elapsed_s": state["elapsed_s"]}

    def save(self, agent, buffers: list[ReplayBuffer], loop: dict, elapsed_s: float) -> None:
        """Write the rows added since the last save, then the state that points at them."""
        hi = buffers[0].size
        name = f"rows_{self.rows:09d}-{hi:09d}.npz"
        arrays = {f"{m}.{col}": values for m, buffer in enumerate(buffers)
                  for col, values in buffer.arrays(hi, start=self.rows).items()}
        with atomic_path(self.folder / name) as tmp, open(tmp, "wb") as f:
            np.savez(f, **arrays)
        chunks = [*self.chunks, name]
        save_torch(self.folder / STATE_FILE, {
            "key": self.key, "agent": agent.state_dict(), "loop": loop, "rng": rng_state(),
            "chunks": chunks, "rows": hi, "elapsed_s": elapsed_s})
        self.chunks, self.rows = chunks, hi

    def clear(self) -> None:
        remove_group_dir(self.folder)
