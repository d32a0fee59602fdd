"""A real two-node Ray cluster on this machine: a head with no CPUs (every task and trial runs on
the worker) and a worker node started from another directory, without PYTHONPATH, in its own
mount namespace where the checkout's mtbrl/ and any installed copy are hidden, so it imports mtbrl
only from what the driver ships. tiny.yaml through stages 0-2, a SIGKILL of the driver, a
resume; then a node that cannot see the workspace stops the sweep at once. And the cluster
files of docs/cluster/."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
RAY = str(Path(sys.executable).parent / "ray")
BASE_ENV = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "RAY_ADDRESS")}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _installed_package() -> Path | None:
    """Where this interpreter imports mtbrl from without PYTHONPATH (an installed copy)."""
    out = subprocess.run([sys.executable, "-c", "import mtbrl, os; print(os.path.dirname(mtbrl.__file__))"],
                         capture_output=True, text=True, cwd="/", env=BASE_ENV, timeout=120)
    return Path(out.stdout.strip()) if out.returncode == 0 and out.stdout.strip() else None


def _can_unshare() -> bool:
    probe = subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c",
                            f"mount -t tmpfs none {REPO / 'mtbrl'} && test ! -e {REPO / 'mtbrl' / '__init__.py'}"],
                           capture_output=True, timeout=30) if shutil.which("unshare") else None
    return probe is not None and probe.returncode == 0


def _node(address: str, cwd: Path, hidden: list[Path], cpus: int) -> subprocess.Popen:
    """`ray start --block` joining `address`, from `cwd`, with `hidden` paths covered by empty
    tmpfs mounts in a mount namespace of its own (what another machine would not have)."""
    mounts = " && ".join(f"mount -t tmpfs none {p}" for p in hidden)
    start = (f"exec {RAY} start --address={address} --block --num-cpus={cpus} "
             "--object-store-memory=134217728 --disable-usage-stats")
    return subprocess.Popen(["unshare", "--mount", "--propagation", "private", "sh", "-c",
                             f"{mounts} && cd {cwd} && {start}"], env=BASE_ENV, cwd=cwd,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _wait_nodes(address: str, n: int, deadline: float) -> None:
    seen = ""
    while time.time() < deadline:
        out = subprocess.run([sys.executable, "-c", f"import ray; ray.init(address='{address}', "
                              "log_to_driver=False); print(len([x for x in ray.nodes() if x['Alive']]))"],
                             capture_output=True, text=True, env=BASE_ENV, timeout=300, cwd="/")
        seen = out.stdout.strip().splitlines()[-1:] or out.stderr.strip().splitlines()[-1:]
        if out.returncode == 0 and seen == [str(n)]:
            return
        time.sleep(2)
    raise AssertionError(f"{n} nodes did not join {address}: {seen}")


@pytest.mark.timeout(2400)
def test_tiny_sweep_on_two_nodes_with_a_worker_that_sees_only_the_workspace(tmp_path):
    if not _can_unshare():
        pytest.skip("needs `unshare --mount` (root or user namespaces) to hide the checkout "
                    "from the worker node")
    # the package's sources (the checkout's mtbrl/ and any installed copy), not the interpreter:
    # a fresh clone's .venv lives inside the checkout, and a worker machine has its own Python
    hidden = [REPO / "mtbrl"] + [p for p in [_installed_package()]
                                 if p and not p.is_relative_to(REPO / "mtbrl")]
    root, cwds = tmp_path / "workspace", tmp_path / "cwd"
    for d in (root, cwds / "head", cwds / "worker", cwds / "blind"):
        d.mkdir(parents=True)
    port = _free_port()
    address = f"127.0.0.1:{port}"
    head = subprocess.Popen([RAY, "start", "--head", "--block", "--node-ip-address=127.0.0.1",
                             f"--port={port}", "--num-cpus=0", "--include-dashboard=false",
                             "--object-store-memory=134217728", "--disable-usage-stats"],
                            env=BASE_ENV, cwd=cwds / "head", stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    nodes = [head]
    driver_env = {**BASE_ENV, "PYTHONPATH": str(REPO), "TUNE_GLOBAL_CHECKPOINT_S": "0.5"}
    sweep = [sys.executable, "-m", "mtbrl.cli", "sweep", str(REPO / "tune_configs" / "tiny.yaml"),
             "--root", str(root), "--address", address, "--storage", f"file://{tmp_path}/tune"]
    try:
        time.sleep(3)
        nodes.append(_node(address, cwds / "worker", hidden, cpus=2))
        _wait_nodes(address, 2, time.time() + 900)
        proc = subprocess.Popen(sweep, env=driver_env, cwd=tmp_path, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        table = root / "results" / "tiny" / "trials.parquet"
        finished: set[str] = set()
        deadline = time.time() + 1500
        while time.time() < deadline and proc.poll() is None and not finished:
            try:
                finished = {t["trial_id"] for t in pq.read_table(table).to_pylist()
                            if t["status"] == "TERMINATED"}
            except Exception:  # noqa: BLE001 - not written yet, or being replaced
                pass
            time.sleep(0.5)
        if proc.poll() is not None:
            raise AssertionError(f"the sweep ended before the kill:\n{proc.stdout.read()[-4000:]}")
        time.sleep(1.0)  # let Tune snapshot the finished trial
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        assert finished, "a trial finished before the kill"
        time.sleep(3)
        out = subprocess.run(sweep + ["--resume"], env=driver_env, cwd=tmp_path,
                             capture_output=True, text=True, timeout=1500)
        assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
        trials = pq.read_table(table).to_pandas()
        assert len(trials) == 4 and set(trials.status) == {"TERMINATED"}
        assert set(trials.epochs_done) == {2} and (trials.stage0_s > 0).all()
        metrics = pd.read_parquet(root / "results" / "tiny" / "metrics.parquet")
        assert len(metrics) == 16 == len(metrics.drop_duplicates(["trial_id", "epoch", "task_index"]))
        assert sorted(metrics["distill.margin"].unique()) == [0.0, 2.0]
        for name in finished:
            starts = (root / "runs" / "sweeps" / "tiny" / name / "trial_starts.log").read_text()
            assert len(starts.splitlines()) == 1, f"{name} finished before the kill: not redone"
        # a node that cannot see the workspace: the sweep stops before anything runs
        nodes.append(_node(address, cwds / "blind", hidden + [root], cpus=1))
        _wait_nodes(address, 3, time.time() + 900)
        blind = subprocess.run(sweep + ["--resume"], env=driver_env, cwd=tmp_path,
                               capture_output=True, text=True, timeout=600)
        assert blind.returncode == 2
        lines = blind.stderr.strip().splitlines()
        assert lines[-1].startswith(f"mtbrl: error: workspace {root} is not visible from Ray node"), \
            blind.stderr[-3000:]
    finally:
        for node in reversed(nodes):
            _stop(node)


def test_cluster_files_are_valid_and_set_up_token_authentication():
    from ray.autoscaler._private.util import prepare_config, validate_config

    launcher = yaml.safe_load((REPO / "docs" / "cluster" / "mtbrl-cluster.yaml").read_text())
    validate_config(prepare_config(launcher))
    assert "~/.ray/auth_token" in launcher["file_mounts"]
    for cmd in (launcher["head_start_ray_commands"] + launcher["worker_start_ray_commands"]):
        assert cmd.startswith("ray stop") or cmd.startswith("RAY_AUTH_MODE=token ray start")
    job = yaml.safe_load((REPO / "docs" / "cluster" / "mtbrl-rayjob.yaml").read_text())
    assert job["kind"] == "RayJob" and job["spec"]["entrypoint"].startswith("mtbrl sweep ")
    spec = job["spec"]["rayClusterSpec"]
    pods = [spec["headGroupSpec"]["template"]] + [g["template"] for g in spec["workerGroupSpecs"]]
    pods.append(job["spec"]["submitterPodTemplate"])
    for pod in pods:
        for container in pod["spec"]["containers"]:
            env = {e["name"]: e for e in container["env"]}
            assert env["RAY_AUTH_MODE"]["value"] == "token"
            assert env["RAY_AUTH_TOKEN"]["valueFrom"]["secretKeyRef"]["key"] == "auth_token"
