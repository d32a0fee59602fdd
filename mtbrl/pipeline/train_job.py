"""Stage 2 as a Ray Train job: a TorchTrainer with 1..N CPU or GPU workers, the K tasks split
across them; checkpoints of the full state every epoch, resumed from the last one.

The loop talks to a small session object, so the same loop runs under Ray Train, inside a Tune
trial, or in-process (one worker, no Train job), and writes the results table from rank 0. The
session also says which device the loop runs on: Ray Train's own `get_device()` in a Train
worker, the GPU Ray gave a Tune trial, `cfg.device` resolved in-process.
"""

from __future__ import annotations

import shutil
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import torch

from mtbrl.config import ExperimentConfig, dump_yaml, from_dict, to_dict
from mtbrl.errors import TrainingError
from mtbrl.fileio import write_atomic_text
from mtbrl.pipeline import results
from mtbrl.pipeline.artifacts import load_torch, save_torch
from mtbrl.pipeline.distributed import (average_gradients, broadcast_parameters, gather_objects,
                                        make_gather)
from mtbrl.nets import resolve_device
from mtbrl.pipeline.runtime import gpu_request, set_torch_threads, task_device
from mtbrl.pipeline.eval_queue import EvaluationQueue
from mtbrl.pipeline.stage2 import build_algorithm, split_tasks

STATE_FILE = "state.pt"
POLICY_FILE = "policy.pt"


class LocalSession:
    """One worker, no Ray Train: checkpoints under `run_dir/checkpoints/epoch_NNNNN`."""

    rank, world_size = 0, 1

    def __init__(self, run_dir: str | Path, keep: int = 2):
        self.dir, self.keep = Path(run_dir) / "checkpoints", keep

    def device(self, spec: str) -> torch.device:
        """`spec` in this process (inside a Ray task or trial: the GPU Ray gave it, if any)."""
        return task_device(spec)

    @contextmanager
    def checkpoint_dir(self):
        done = sorted(self.dir.glob("epoch_*")) if self.dir.exists() else []
        yield done[-1] if done else None

    def report(self, metrics: dict, checkpoint_dir: Path | None) -> None:
        if checkpoint_dir is None:
            return
        target = self.dir / f"epoch_{metrics['epoch']:05d}"
        tmp = self.dir / f".{target.name}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(checkpoint_dir, tmp)
        shutil.rmtree(target, ignore_errors=True)
        tmp.rename(target)
        for old in sorted(self.dir.glob("epoch_*"))[: -self.keep]:
            shutil.rmtree(old, ignore_errors=True)


class TrainSession:
    """Inside a Ray Train worker."""

    def __init__(self):
        import ray.train

        self.train = ray.train
        ctx = ray.train.get_context()
        self.rank, self.world_size = ctx.get_world_rank(), ctx.get_world_size()

    def device(self, spec: str) -> torch.device:
        """Ray Train's device for this worker: its GPU when the job reserved GPUs, else the CPU."""
        from ray.train.torch import get_device

        if spec == "cpu":
            return torch.device("cpu")
        device = get_device()
        if isinstance(device, list):  # several GPUs per worker: this code uses the first
            device = device[0]
        if device.type == "cuda":
            torch.cuda.set_device(device)  # NCCL's collectives of objects use the current device
            resolve_device(device)  # the TF32 setting
        elif spec != "auto":
            raise TrainingError(f"device is {spec!r} but this Train worker was given no GPU "
                                "(stage2.gpus_per_worker)")
        return device

    @contextmanager
    def checkpoint_dir(self):
        ckpt = self.train.get_checkpoint()
        if ckpt is None:
            yield None
        else:
            with ckpt.as_directory() as d:
                yield Path(d)

    def report(self, metrics: dict, checkpoint_dir: Path | None) -> None:
        ckpt = None if checkpoint_dir is None else self.train.Checkpoint.from_directory(checkpoint_dir)
        self.train.report(metrics, checkpoint=ckpt)


def stage2_loop(config: dict, session) -> None:
    """Train `cfg.method` for cfg.stage2.epochs epochs; evaluate every eval_every epochs, while
    the next epochs train where config["children"] reserves CPUs for it (eval_queue.py)."""
    cfg = config["cfg"]  # the run's config, resolved once (a dict from an older mtbrl)
    cfg = cfg if isinstance(cfg, ExperimentConfig) else from_dict(ExperimentConfig, cfg, "stage2 config")
    rank, world = session.rank, session.world_size
    set_torch_threads(cfg.stage2.cpus_per_worker)
    keys = config["keys"]
    counts = [len(split_tasks(len(keys), world, r)) for r in range(world)]
    local = split_tasks(len(keys), world, rank)
    parallel = world > 1
    algo = build_algorithm(cfg, config["root"], config["data_dir"], keys, local, world,
                           gather=make_gather(counts) if parallel else None,
                           grad_sync=average_gradients if parallel else None,
                           device=session.device(cfg.device))
    if parallel:
        broadcast_parameters(algo.model)
    start_epoch, wall_before, written, evaluation_state = 0, 0.0, None, None
    with session.checkpoint_dir() as d:
        if d is not None:
            state = load_torch(Path(d) / STATE_FILE)
            algo.load_state_dict(state["algo"])
            start_epoch, wall_before = state["epoch"] + 1, state["wall_s"]
            # rows not yet in the table travel in the checkpoint (older ones: all were written)
            written = state.get("results", {"written": state["epoch"]})
            evaluation_state = state.get("evaluation")  # an evaluation under way, and its rows
    run_dir = Path(config["run_dir"])
    writer = None
    if rank == 0:
        write_atomic_text(run_dir / "config.yaml", dump_yaml(cfg))
        writer = results.ResultsWriter(config["table"], config["identity"]["trial_id"],
                                       results.results_schema(config["settings"]),
                                       config.get("flush_units", results.FLUSH_UNITS)).start(written)
    ident = config["identity"]
    epochs = cfg.stage2.epochs if algo.trains else 1
    start = time.time()

    def clock() -> float:  # the run's time so far, resumed runs included
        return wall_before + time.time() - start

    queue = None
    if rank == 0:
        def emit(epoch: int, progress: dict, metrics: dict, evaluations) -> None:
            writer.add(epoch, results.epoch_rows(ident, "stage2", progress, metrics, evaluations,
                                                 cfg.evaluation.split), final=epoch == epochs - 1)

        queue = EvaluationQueue(cfg, epochs, config.get("children", {}), emit, clock)
        queue.load_state_dict(evaluation_state)
    for epoch in range(start_epoch, epochs):
        sums: dict[str, float] = {}
        steps = cfg.stage2.steps_per_epoch if algo.trains else 0
        for _ in range(steps):
            for k, v in algo.train_step().items():
                sums[k] = sums.get(k, 0.0) + v
        metrics = {k: v / max(steps, 1) for k, v in sums.items()}
        _check(metrics, epoch, cfg)
        state = algo.state_dict()
        if parallel:  # every rank owns its tasks' generators: collect them all
            merged = {}
            for part in gather_objects(state.get("generators", {})):
                merged.update(part)
            state["generators"] = merged
        progress = {"epoch": epoch, "gradient_steps": algo.steps}
        report = {**progress, **metrics}
        if rank == 0:
            finished = queue.end_epoch(epoch, progress, metrics, lambda: algo.policy("cpu"))
            if finished is not None:  # an evaluation finished now (of this epoch or an earlier one)
                report["evaluated_epoch"], report["mean_return"] = finished
        wall = report["wall_s"] = clock()
        if rank == 0:
            with tempfile.TemporaryDirectory() as tmp:
                save_torch(Path(tmp) / STATE_FILE, {"algo": state, "epoch": epoch, "wall_s": wall,
                                                    "config": to_dict(cfg),
                                                    "results": writer.state_dict(),
                                                    "evaluation": queue.state_dict()})
                session.report(report, Path(tmp))
        else:
            session.report(report, None)
    if rank == 0:
        writer.flush()
        save_torch(run_dir / POLICY_FILE, algo.policy("cpu"))


def load_policy(run_dir: str | Path):
    """The policy a finished stage-2 run exported (any method's ContextPolicy, on the CPU)."""
    return load_torch(Path(run_dir) / POLICY_FILE)


def _check(metrics: dict, epoch: int, cfg: ExperimentConfig) -> None:
    for key, value in metrics.items():
        if value != value:
            raise TrainingError(f"NaN in {key} at epoch {epoch} ({cfg.method}); lower the learning "
                                "rate or check the task batches")
    if metrics.get("accepted_frac") == 0.0:
        d = cfg.distill
        if d.next_state_threshold is None:
            which, pronoun, ensembles = f"distill.reward_threshold={d.reward_threshold}", "it", "reward"
        else:  # tasks differ in dynamics: a transition must pass both thresholds
            which = (f"distill.reward_threshold={d.reward_threshold} with "
                     f"distill.next_state_threshold={d.next_state_threshold}")
            pronoun, ensembles = "them", "reward and next-state"
        raise TrainingError(
            f"empty context after relabelling in epoch {epoch}: {which} accepted no transition "
            f"of another task; raise {pronoun} or check the {ensembles} ensembles")


def _train_loop_per_worker(config: dict) -> None:
    stage2_loop(config, TrainSession())


def _gradient_probe_loop(config: dict) -> None:
    """Diagnostic: the all-reduced gradients of the first step, reported by rank 0."""
    session = TrainSession()
    cfg = from_dict(ExperimentConfig, config["cfg"], "stage2 config")
    set_torch_threads(cfg.stage2.cpus_per_worker)
    keys, world = config["keys"], session.world_size
    counts = [len(split_tasks(len(keys), world, r)) for r in range(world)]
    parallel = world > 1
    algo = build_algorithm(cfg, config["root"], config["data_dir"], keys,
                           split_tasks(len(keys), world, session.rank), world,
                           gather=make_gather(counts) if parallel else None,
                           grad_sync=average_gradients if parallel else None,
                           device=session.device(cfg.device))
    if parallel:
        broadcast_parameters(algo.model)
    algo.train_step(apply=False)
    grads = torch.cat([p.grad.reshape(-1) for p in algo.model.parameters()]).cpu()
    if session.rank == 0:
        with tempfile.TemporaryDirectory() as tmp:
            torch.save(grads, Path(tmp) / "grads.pt")
            session.report({"epoch": 0}, Path(tmp))
    else:
        session.report({"epoch": 0}, None)


def first_step_gradients(cfg: ExperimentConfig, root: str | Path, stages, workers: int,
                         run_dir: str | Path) -> torch.Tensor:
    """The gradients of the first stage-2 step as `workers` Train workers all-reduce them."""
    from ray.train import RunConfig
    from ray.train.torch import TorchTrainer

    config = {"cfg": to_dict(cfg), "root": str(Path(root).absolute()),
              "data_dir": str(stages.data_dir), "keys": [s["keys"] for s in stages.teachers]}
    trainer = TorchTrainer(_gradient_probe_loop, train_loop_config=config,
                           scaling_config=scaling_config(cfg, workers, cpus=1),
                           torch_config=torch_config(cfg),
                           run_config=RunConfig(name="probe", storage_path=str(Path(run_dir).absolute())))
    result = trainer.fit()
    with result.checkpoint.as_directory() as d:
        return torch.load(Path(d) / "grads.pt")


def run_stage2(cfg: ExperimentConfig, root: str | Path, run_dir: str | Path, stages,
               experiment: str = "manual", trial_id: str | None = None, in_process: bool = False,
               params: dict | None = None, show: bool = True, table: str | None = None,
               settings: tuple = (), callbacks: tuple = (), children: dict | None = None) -> list[dict]:
    """Run (or resume) the stage-2 method of `cfg`; returns its rows of the results table
    (`table`: by default run_dir/metrics.parquet). `callbacks`: Ray Train callbacks, e.g. Tune's
    bridge when the run is a Tune trial; `children`: see stage2_config (default: 1-CPU
    evaluation tasks in-process, and in a Train job, which reserves no CPU for them, the
    evaluation runs in rank 0 itself)."""
    run_dir = Path(run_dir).absolute()
    train = not (in_process or cfg.stage2.num_workers < 1)
    children = children or ({"cpus": None} if train else {"cpus": 1})
    own = table is None  # its own table: a part per epoch (progress lines), compacted at the end
    config = stage2_config(cfg, root, run_dir, stages, experiment, trial_id or run_dir.name, params,
                           table, settings, children, 1 if own else results.FLUSH_UNITS)
    if own:  # a sweep's driver prepares and compacts the sweep's table
        results.prepare(config["table"])
    mine = f"{config['table'].rstrip('/')}/{config['identity']['trial_id']}"
    watcher = _Watcher(config["table"], config["identity"]["trial_id"], cfg.stage2.epochs,
                       cfg.method, show)
    watcher.start()
    try:
        if not train:
            stage2_loop(config, LocalSession(run_dir))
        else:
            _fit_trainer(cfg, run_dir, config, callbacks)
    finally:
        watcher.stop()
    if own:
        results.compact(config["table"], config["identity"]["trial_id"])
    return results.read_results(mine).to_pylist()


def stage2_config(cfg: ExperimentConfig, root: str | Path, run_dir: str | Path, stages,
                  experiment: str, trial_id: str, params: dict | None = None,
                  table: str | None = None, settings: tuple = (), children: dict | None = None,
                  flush_units: int = results.FLUSH_UNITS) -> dict:
    """What `stage2_loop` needs (it travels to Train workers): the config object itself; rows
    go to the results table `table` (a path or URI; default run_dir/metrics.parquet) with a
    column for each of the sweep's `settings`; `children`: how evaluation tasks are reserved
    (evaluate_policy's cpus and placement_group; default 1 CPU each, scheduled by Ray);
    `flush_units`: epochs per part of the table (the rows in between travel in checkpoints)."""
    run_dir = Path(run_dir).absolute()
    run_dir.mkdir(parents=True, exist_ok=True)
    keys = [s["keys"] for s in stages.teachers]
    return {"cfg": cfg, "root": str(Path(root).absolute()), "data_dir": str(stages.data_dir),
            "keys": keys, "run_dir": str(run_dir), "children": children or {"cpus": 1},
            "flush_units": flush_units,
            "table": str(table or run_dir / "metrics.parquet"), "settings": list(settings),
            "identity": results.identity(cfg, experiment, trial_id, params,
                                         (stages.stage0_s, stages.stage1_s),
                                         {"data": stages.data_dir.name, "teachers": keys}, settings)}


def scaling_config(cfg: ExperimentConfig, workers: int, cpus: int):
    """`workers` Train workers of `cpus` CPUs and stage2.gpus_per_worker GPUs each (none for
    device cpu, or for device auto on a cluster without GPUs)."""
    from ray.train import ScalingConfig

    gpus = gpu_request(cfg.stage2.gpus_per_worker, cfg.device, "stage2.gpus_per_worker")
    resources = {"CPU": cpus, **({"GPU": gpus} if gpus else {})}
    return ScalingConfig(num_workers=workers, use_gpu=bool(gpus), resources_per_worker=resources)


def torch_config(cfg: ExperimentConfig):
    """The process group's backend follows the workers' device: NCCL on GPUs, gloo on CPUs."""
    from ray.train.torch import TorchConfig

    gpus = gpu_request(cfg.stage2.gpus_per_worker, cfg.device, "stage2.gpus_per_worker")
    return TorchConfig(backend="nccl" if gpus else "gloo")


def _fit_trainer(cfg: ExperimentConfig, run_dir: Path, config: dict, callbacks=()) -> None:
    from ray.train import CheckpointConfig, RunConfig
    from ray.train.torch import TorchTrainer

    s2 = cfg.stage2
    trainer = TorchTrainer(
        _train_loop_per_worker, train_loop_config=config,
        scaling_config=scaling_config(cfg, s2.num_workers, s2.cpus_per_worker),
        torch_config=torch_config(cfg),
        run_config=RunConfig(name="train", storage_path=str(run_dir), callbacks=list(callbacks),
                             checkpoint_config=CheckpointConfig(num_to_keep=2)))
    result = _fit_interruptibly(trainer)
    if result.error is not None:
        raise result.error


def _fit_interruptibly(trainer):
    """`trainer.fit()`, run in a helper thread when called on the main thread: there Ray Train
    installs its own SIGINT handler, whose Ctrl-C ends the process with status 1 and no message;
    this way Ctrl-C reaches the caller as KeyboardInterrupt (the CLI's exit 130 and how to
    resume), and the job's actors end with the driver. Every epoch is checkpointed already."""
    if threading.current_thread() is not threading.main_thread():
        return trainer.fit()
    box: dict = {}

    def fit() -> None:
        try:
            box["result"] = trainer.fit()
        except BaseException as exc:  # noqa: BLE001 - re-raised on the main thread below
            box["error"] = exc

    thread = threading.Thread(target=fit, name="train-fit", daemon=True)
    thread.start()
    while thread.is_alive():
        thread.join(0.5)
    if "error" in box:
        raise box["error"]
    return box["result"]


class _Watcher:
    """Prints one progress line per finished epoch from the result parts rank 0 writes (only
    the parts it has not read yet)."""

    def __init__(self, table: str, trial_id: str, epochs: int, method: str, show: bool):
        self.table, self.trial_id, self.epochs, self.method, self.show = (table, trial_id, epochs,
                                                                          method, show)
        self.seen, self.parts = -1, set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        if self.show:
            self._thread.start()

    def stop(self) -> None:
        if self.show:
            self._stop.set()
            self._thread.join()
            self._poll()

    def _run(self) -> None:
        while not self._stop.wait(1.0):
            self._poll()

    def _poll(self) -> None:
        rows = results.new_parts(self.table, self.trial_id, self.parts)
        for epoch in sorted({r["epoch"] for r in rows if r["epoch"] > self.seen}):
            epoch_rows = [r for r in rows if r["epoch"] == epoch]
            r = epoch_rows[0]
            ret = f", test return {r['mean_return']:.1f}" if r["mean_return"] is not None else ""
            loss = f"loss {r['loss']:.3f}" if r["loss"] is not None else "evaluation only"
            print(f"[{self.method}] epoch {epoch + 1}/{self.epochs}: {loss}{ret} "
                  f"({r['wall_s']:.0f} s)", flush=True)
            self.seen = epoch
