"""Stage 0's checkpoint inside one Ray task: a group of batched SACs saved every
`collect.checkpoint_every` steps, so a stopped collection goes on from its last checkpoint
instead of from step 0, and ends with the same files bit for bit as an uninterrupted one.

One folder per group, `<collection>/.partial/group_<first>-<last>/`:
- `rows_<lo>-<hi>.npz`: the transitions of steps lo..hi-1 of every task of the group. The buffers
  only grow, so each checkpoint writes only the rows added since the one before.
- `state.pt`: the SAC agent (networks, targets, optimisers, temperature), the interaction loop
  (`algos.online.run_sac`'s loop state: step, observations, episodes, logs, each env's MuJoCo
  data and generators), the global generators, the time spent so far, the chunk files it covers
  and the key of what it makes. Written after its chunk, each under a temporary name renamed into
  place, so a stop at any moment leaves the previous checkpoint whole.

A checkpoint whose key is not this group's (another seed, group or setting) is ignored and
replaced. The folder is removed once the group's task files are written.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from mtbrl.algos.online import ReplayBuffer
from mtbrl.config import stable_hash
from mtbrl.fileio import atomic_path
from mtbrl.pipeline.artifacts import load_torch, save_torch
from mtbrl.pipeline.runtime import rng_state, set_rng_state

STATE_FILE = "state.pt"


def group_dir(out_dir: str | Path, task_indices: list[int]) -> Path:
    return Path(out_dir) / ".partial" / f"group_{task_indices[0]:02d}-{task_indices[-1]:02d}"


class GroupCheckpoint:
    """Save and restore one group's collection; `key` is everything that decides what it makes."""

    def __init__(self, folder: str | Path, key: dict):
        self.folder, self.key = Path(folder), stable_hash(key)
        self.chunks: list[str] = []
        self.rows = 0

    def restore(self, agent, buffers: list[ReplayBuffer]) -> dict | None:
        """Load the checkpoint into `agent`, `buffers` (empty) and the global generators; return
        {"loop": loop state, "elapsed_s": seconds spent before it}, or None where there is no
        usable checkpoint (none, another key's, or unreadable: its folder is then removed and
        the group starts from step 0, with one line saying why)."""
        path = self.folder / STATE_FILE
        if not path.exists():
            return None
        try:
            state = load_torch(path)
            if state.get("key") != self.key:
                raise ValueError("it was made with other settings, seeds or group")
            for name in state["chunks"]:
                with np.load(self.folder / name) as chunk:
                    for m, buffer in enumerate(buffers):
                        buffer.extend({col: chunk[f"{m}.{col}"] for col in buffer.columns})
            if any(b.size != state["rows"] for b in buffers):
                raise ValueError(f"its chunks hold {buffers[0].size} rows, not {state['rows']}")
        except Exception as exc:  # noqa: BLE001 - any unusable checkpoint means starting over
            for buffer in buffers:
                buffer.size = 0
            print(f"{self.folder}: not resuming from this checkpoint ({exc}); starting at step 0",
                  flush=True)
            self.clear()
            return None
        agent.load_state_dict(state["agent"])
        set_rng_state(state["rng"])
        self.chunks, self.rows = list(state["chunks"]), state["rows"]
        return {"loop": state["loop"], "elapsed_s": state["elapsed_s"]}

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
        shutil.rmtree(self.folder, ignore_errors=True)
        parent = self.folder.parent
        if parent.name == ".partial" and parent.exists() and not any(parent.iterdir()):
            parent.rmdir()
