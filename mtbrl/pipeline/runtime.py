"""Ray start-up and per-task resources: the only place that decides how Ray is reached, what
GPUs a Ray task or worker asks for, and which device it then runs on."""

from __future__ import annotations

import os
import random

import numpy as np
import torch

DEFAULT_OBJECT_STORE = 256 * 1024 * 1024


def ensure_ray(address: str | None = None, num_cpus: int | None = None) -> None:
    """Connect to `address` (or $RAY_ADDRESS), else start a local cluster sized to the machine."""
    import ray

    if ray.is_initialized():
        return
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    address = address or os.environ.get("RAY_ADDRESS")
    runtime_env = package_runtime_env()
    if address:
        ray.init(address=address, runtime_env=runtime_env, log_to_driver=False)
    else:
        # address="local": always a new cluster, never a stale one a `ray start` left behind
        ray.init(address="local", num_cpus=num_cpus or os.cpu_count(), include_dashboard=False,
                 object_store_memory=DEFAULT_OBJECT_STORE, runtime_env=runtime_env,
                 log_to_driver=False)


def package_runtime_env() -> dict:
    """Workers import the package this driver runs, wherever they are: Ray uploads the `mtbrl`
    folder (py_modules) and puts it first on every worker's path, so a node needs only the
    dependencies installed, not this checkout or the same version of mtbrl."""
    import mtbrl

    return {"py_modules": [os.path.dirname(os.path.abspath(mtbrl.__file__))],
            "excludes": ["__pycache__", "*.pyc"]}


def check_workspace(root: str, timeout: float = 120.0) -> None:
    """Fail at once, in one line, if a node of the cluster cannot see the workspace `root`
    (stages 0-1 artifacts, Train checkpoints and results live there; it must be one file system
    mounted at the same path on every node). A file written here is looked for on each node."""
    import uuid

    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    from mtbrl.errors import MtbrlError

    token = uuid.uuid4().hex
    probe = os.path.join(root, ".mtbrl", f"visible-{token}")
    os.makedirs(os.path.dirname(probe), exist_ok=True)
    with open(probe, "w") as f:
        f.write(token)

    @ray.remote(num_cpus=0)
    def sees(path: str, expected: str) -> bool:
        try:
            with open(path) as f:
                return f.read() == expected
        except OSError:
            return False

    try:
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        refs = [sees.options(scheduling_strategy=NodeAffinitySchedulingStrategy(
            n["NodeID"], soft=False)).remote(probe, token) for n in nodes]
        blind = [n for n, ok in zip(nodes, ray.get(refs, timeout=timeout)) if not ok]
    finally:
        os.unlink(probe)
    if blind:
        where = ", ".join(f"{n.get('NodeManagerAddress')} (node {n['NodeID'][:8]})" for n in blind)
        raise MtbrlError(f"workspace {root} is not visible from Ray node {where}: put --root on a "
                         "file system that every node mounts at the same path (docs/cluster.md)")


def assigned_cpus(default: int = 1) -> int:
    """The CPUs Ray assigned to the current task or actor (default outside Ray)."""
    try:
        import ray

        if ray.is_initialized():
            cpus = ray.get_runtime_context().get_assigned_resources().get("CPU")
            if cpus:
                return max(1, int(round(cpus)))
    except Exception:  # noqa: BLE001 - outside a Ray worker there is nothing to read
        pass
    return default


def gpu_request(amount: float, device: str, key: str) -> float:
    """The GPUs a Ray task, Train worker or Tune trial asks for, given the config's `amount`
    (`key` names it in errors) and the `device` setting: none for device cpu; `amount` where
    the cluster has GPUs; none for device auto on a cluster without (so a preset sized for a GPU
    still runs on CPUs); an error for device cuda that cannot be met."""
    import ray

    from mtbrl.errors import ConfigError

    if device == "cpu" or (amount <= 0 and device == "auto"):
        return 0.0
    if amount <= 0:
        raise ConfigError(f"device is {device!r} but {key} is 0: a Ray task sees a GPU only "
                          "if it asks for one; set it above 0 or use device auto")
    ensure_ray()  # the cluster the tasks will run on (a no-op once connected)
    have = ray.cluster_resources().get("GPU", 0.0)
    if have <= 0:
        if device == "auto":
            return 0.0
        raise ConfigError(f"device is {device!r} but the Ray cluster has no GPU ({key}={amount})")
    if amount > have:
        raise ConfigError(f"{key}={amount} but the Ray cluster has {have:g} GPU(s)")
    return float(amount)


def task_device(spec: str):
    """The device of the current Ray task, actor or trial: the GPU Ray assigned to it (device
    auto or cuda, which inside Ray means Ray's choice of GPU), else the CPU (auto, cpu). Outside
    Ray it is `spec` resolved in this process."""
    from mtbrl.nets import resolve_device

    if spec == "cpu":
        return torch.device("cpu")
    gpus = None
    try:
        import ray

        if ray.is_initialized():
            gpus = ray.get_runtime_context().get_assigned_resources().get("GPU", 0.0)
    except Exception:  # noqa: BLE001 - the driver has no assigned resources
        gpus = None
    if gpus is None:
        return resolve_device(spec)
    if gpus > 0:
        return resolve_device("cuda")
    if spec == "auto":
        return torch.device("cpu")
    from mtbrl.errors import ConfigError

    raise ConfigError(f"device is {spec!r} but this Ray task was given no GPU")


def set_torch_threads(default: int = 1) -> int:
    """torch threads = the CPUs Ray assigned (never through OMP_NUM_THREADS); also keeps freed
    large buffers in the heap (see `keep_freed_memory`)."""
    n = assigned_cpus(default)
    torch.set_num_threads(n)
    keep_freed_memory()
    return n


def keep_freed_memory() -> bool:
    """glibc returns every freed block above 32 MiB to the kernel, so each training step that
    allocates a large activation pays first-touch page faults again (measured here: 23 ms to
    allocate and fill 64 MB, 5 ms to refill one). Raising the mmap and trim thresholds keeps
    such blocks for reuse. No effect (False) where the C library is not glibc."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        m_trim_threshold, m_mmap_threshold = -1, -3
        return bool(libc.mallopt(m_mmap_threshold, 1 << 30) and libc.mallopt(m_trim_threshold, 1 << 30))
    except (OSError, AttributeError):
        return False


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def rng_state() -> dict:
    """Every global generator's state, CUDA's too where torch has initialised CUDA."""
    state = {"python": random.getstate(), "numpy": np.random.get_state(),
             "torch": torch.get_rng_state()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        for index, cuda_state in enumerate(state["cuda"][:torch.cuda.device_count()]):
            torch.cuda.set_rng_state(cuda_state, index)
