"""Test-session fixtures: one local Ray cluster and one tiny stage 0-1 workspace per test process.

`make test` runs the suite in two pytest-xdist processes; each is a session of its own, with its
own cluster and workspace (the Makefile's TEST_WORKERS).
"""

from __future__ import annotations

import os

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("RAY_TRAIN_HEALTH_CHECK_INTERVAL_S", "0.2")
os.environ.setdefault("RAY_TRAIN_ENABLE_PREEMPTION_WATCHER", "0")
os.environ.setdefault("RAY_DEDUP_LOGS", "0")

import pytest  # noqa: E402
import torch  # noqa: E402

# One thread in each test process: the other test process, Ray workers and subprocesses share
# the cores, and spinning OpenMP threads on a busy 2-core machine slow every small op down
# several times.
torch.set_num_threads(1)


@pytest.fixture(scope="session")
def ray_session():
    """A 2-CPU local Ray cluster started once per test session."""
    import ray

    from mtbrl.pipeline.runtime import ensure_ray

    ensure_ray(num_cpus=2)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="session")
def tiny_cfg():
    from mtbrl.config import load_preset

    return load_preset("tiny", "HalfCheetahVel")


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory):
    """The workspace shared by every test that needs stages 0-1 of the tiny preset."""
    return tmp_path_factory.mktemp("workspace")


@pytest.fixture(scope="session")
def tiny_data(ray_session, tiny_cfg, tiny_root):
    """Stage 0 on the tiny preset: 2 HalfCheetahVel tasks collected through Ray."""
    from mtbrl.pipeline.collect import collection_dir, run_collection

    out = collection_dir(tiny_root, tiny_cfg)
    summaries = run_collection(tiny_cfg, out, show=False)
    return out, summaries


@pytest.fixture(scope="session")
def tiny_teachers(tiny_data, tiny_cfg, tiny_root):
    """Stage 1 on the tiny preset, trained once through Ray for the whole session."""
    from mtbrl.pipeline.teachers import run_teachers

    return run_teachers(tiny_cfg, tiny_data[0], tiny_root, show=False)
