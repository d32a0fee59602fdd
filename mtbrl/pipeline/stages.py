"""Stages 0-1 on demand: find them in the workspace or make them, once per (distribution, data seed)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from mtbrl.config import ExperimentConfig
from mtbrl.pipeline.collect import collection_dir, run_collection
from mtbrl.pipeline.teachers import run_teachers


@dataclass
class Stages:
    """Where stage 0-1 outputs are, and how long they took when they were made (Table 10)."""

    data_dir: Path
    teachers: list[dict]
    collect: list[dict] = field(default_factory=list)

    @property
    def stage0_s(self) -> float:
        return float(sum(s.get("wall_s", 0.0) for s in self.collect))

    @property
    def stage1_s(self) -> float:
        return float(sum(sum(s["wall_s"].values()) for s in self.teachers))

    def keys(self, component: str) -> list[str | None]:
        return [s["keys"].get(component) for s in self.teachers]


def ensure_stages(cfg: ExperimentConfig, root: str | Path, evaluate: bool = False,
                  address: str | None = None, show: bool = True, make: bool = True) -> Stages:
    """Run (or reuse) the collection and the teachers that `cfg` needs; with `make` False only
    find them, and raise ArtifactError naming what is missing (a caller that holds every CPU
    its Ray tasks would need, which would otherwise wait for them for ever)."""
    start = time.time()
    data_dir = collection_dir(root, cfg)
    collect = run_collection(cfg, data_dir, address=address, show=show, make=make)
    teachers = run_teachers(cfg, data_dir, root, evaluate=evaluate, address=address, show=show,
                            make=make)
    if show:
        print(f"stages 0-1 ready for {cfg.distribution} (data seed {cfg.data_seed}) "
              f"in {time.time() - start:.0f} s")
    return Stages(data_dir, teachers, collect)
