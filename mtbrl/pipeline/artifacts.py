"""The artifact cache: stage outputs stored under a content hash of everything that made them.

`<root>/artifacts/<kind>/<key>/` holds `model.pt` and `meta.json` once complete, and
`checkpoint.pt` while training; a key names (data fingerprint, stage config, seed), so equal
inputs find the finished artifact and a changed input trains a new one beside it.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import torch

from mtbrl.config import stable_hash
from mtbrl.fileio import atomic_path, write_atomic_text
from mtbrl.errors import ArtifactError


def artifact_key(**parts: Any) -> str:
    return stable_hash(parts)


def save_torch(path: str | Path, obj: Any) -> None:
    """torch.save to a temporary name, then rename into place."""
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def load_torch(path: str | Path) -> Any:
    path = Path(path)
    if not path.exists():
        raise ArtifactError(f"{path}: artifact file does not exist")
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same problem to the user
        raise ArtifactError(f"{path}: unreadable artifact ({exc.__class__.__name__}: {exc})") from None


class ArtifactStore:
    def __init__(self, root: str | Path):
        self.root = Path(root) / "artifacts"

    def dir(self, kind: str, key: str) -> Path:
        return self.root / kind / key

    def checkpoint(self, kind: str, key: str) -> Path:
        return self.dir(kind, key) / "checkpoint.pt"

    def exists(self, kind: str, key: str) -> bool:
        return (self.dir(kind, key) / "meta.json").exists() and (self.dir(kind, key) / "model.pt").exists()

    def save(self, kind: str, key: str, state: Any, meta: dict) -> None:
        """Write the model, then its metadata (the completion marker), then drop the checkpoint."""
        folder = self.dir(kind, key)
        save_torch(folder / "model.pt", state)
        write_atomic_text(folder / "meta.json", json.dumps(
            {**meta, "kind": kind, "key": key, "finished_at": time.time()}, indent=1, default=str))
        self.checkpoint(kind, key).unlink(missing_ok=True)

    def load(self, kind: str, key: str) -> tuple[Any, dict]:
        if not self.exists(kind, key):
            raise ArtifactError(f"{self.dir(kind, key)}: missing {kind} artifact; run the stage "
                                "that makes it first (mtbrl teachers ...)")
        return load_torch(self.dir(kind, key) / "model.pt"), self.meta(kind, key)

    def meta(self, kind: str, key: str) -> dict:
        path = self.dir(kind, key) / "meta.json"
        try:
            return json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ArtifactError(f"{path}: unreadable artifact metadata ({exc})") from None
