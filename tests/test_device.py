"""One device reaches every module and tensor, checked without a GPU: with torch's default
device set to `meta`, every tensor made without an explicit device is a meta tensor, and the
first operation mixing it with a CPU tensor fails (or `.item()` on it does). Every stage runs one
update and one act that way on device="cpu": stage 0 (SAC), stage 1 (BCQ, both ensembles),
every stage-2 method through the registry, Alg. 5 and the three transfer methods. The other
tests: the registry, the table of variants and the GPU requests."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from mtbrl.algos.base import Stage2Method
from mtbrl.algos.evaluate import evaluate_task
from mtbrl.algos.transfer import METHODS as TRANSFER_METHODS
from mtbrl.algos.transfer import transfer_run
from mtbrl.config import load_preset
from mtbrl.envs import make_env, task_set
from mtbrl.errors import ConfigError
from mtbrl.methods import DISTILL_VARIANTS, METHODS

DISTRIBUTION = "WalkerParam"  # dynamics differ: the next-state ensemble and its relabelling run too


def tiny_everything():
    """The tiny preset cut to a few steps of each stage (seconds in all)."""
    return load_preset("tiny", DISTRIBUTION).replace({
        "collect.interactions": 40, "collect.sac_steps": 40, "collect.random_steps": 20,
        "collect.horizon": 20, "collect.sac.batch_size": 8, "collect.tasks_per_worker": 2,
        "teachers.bcq.steps": 3, "teachers.bcq.batch_size": 8, "teachers.checkpoint_every": 2,
        "teachers.reward_ensemble.steps": 3, "teachers.reward_ensemble.batch_size": 8,
        "teachers.next_state_ensemble.steps": 3, "teachers.next_state_ensemble.batch_size": 8,
        "distill.batch_size": 8, "distill.context_size": 4, "distill.full_context_size": 8,
        "distill.nr_contexts": 2, "distill.reward_threshold": 1e9,
        "distill.next_state_threshold": 1e9, "contextual_bcq.context_size": 8,
        "pearl.context_size": 8, "pearl.batch_size": 8, "device": "cpu"})


@pytest.fixture
def meta_default():
    torch.set_default_device("meta")
    try:
        yield
    finally:
        torch.set_default_device(None)


def test_every_stage_runs_with_meta_as_the_default_device(meta_default, tmp_path):
    from mtbrl.pipeline.collect import collect_tasks, task_file, task_seed
    from mtbrl.pipeline.stage2 import build_algorithm
    from mtbrl.pipeline.teachers import train_teachers

    assert torch.zeros(1).device.type == "meta"  # what a forgotten device= gives here
    cfg = tiny_everything()
    tasks = task_set(DISTRIBUTION, "train")[:2]
    data_dir = tmp_path / "data"
    paths = [task_file(data_dir, i) for i in range(2)]
    seeds = [task_seed(0, i) for i in range(2)]
    # stage 0: SAC (two tasks batched into one agent), its buffer, updates and acts
    collect_tasks(DISTRIBUTION, [0, 1], tasks, cfg.collect, seeds, paths, device="cpu")
    # stage 1: BCQ teachers (batched), reward and next-state ensembles, checkpoints, evaluation
    summaries = train_teachers(DISTRIBUTION, [0, 1], tasks, paths, cfg.teachers, seeds, tmp_path,
                               evaluate=True, horizon=10, device="cpu")
    assert all(np.isfinite(s["bcq_return"]) for s in summaries)
    keys = [s["keys"] for s in summaries]
    env = make_env(DISTRIBUTION, task=task_set(DISTRIBUTION, "test")[0], horizon=5)
    full_policy = None
    for method in METHODS:  # stage 2: one update and one act of every method
        algo = build_algorithm(cfg.replace({"method": method}), tmp_path, data_dir, keys, [0, 1],
                               device="cpu")
        assert isinstance(algo, Stage2Method)
        metrics = algo.train_step()
        assert all(np.isfinite(v) for v in metrics.values()), (method, metrics)
        policy = algo.policy("cpu")
        result = evaluate_task(policy, env, episodes=2, report_from=1, seed=0)  # Alg. 5
        assert np.isfinite(result.reported_return), method
        algo.load_state_dict(algo.state_dict())
        full_policy = policy if method == "full" else full_policy
    transfer = dataclasses.replace(cfg.transfer, imitation_transitions=12, imitation_steps=2,
                                   env_steps=12, eval_every=6, warmup_steps=6,
                                   sac=dataclasses.replace(cfg.transfer.sac, batch_size=4))
    for method in TRANSFER_METHODS:  # Alg. 8-9 and the two references
        eval_env = make_env(DISTRIBUTION, task=task_set(DISTRIBUTION, "test")[0], horizon=5)
        curve = transfer_run(method, env, transfer, cfg.distill.q_hidden, seed=0,
                             students=full_policy, device="cpu", eval_env=eval_env)
        assert all(np.isfinite(curve["returns"])), method


def test_the_registry_builds_every_method_and_the_variant_table_drives_the_step():
    from mtbrl.pipeline.results import identity
    from mtbrl.pipeline.stage2 import BUILDERS

    assert set(BUILDERS) == set(METHODS)
    cfg = load_preset("tiny", "HalfCheetahVel")
    for name, variant in DISTILL_VARIANTS.items():
        ident = identity(cfg.replace({"method": name}), "e", "t")
        assert ident["ablation"] == ("none" if name == "full" else name)
        one = identity(cfg.replace({"method": name, "teachers.reward_ensemble.members": 1}), "e", "t")
        assert one["ablation"].endswith("single_reward_network") == variant.relabelling
        assert hasattr(cfg.distill, variant.context)
        assert variant.context_sets is None or hasattr(cfg.distill, variant.context_sets)
        assert variant.triplet != "relabelled" or variant.relabelling
    with pytest.raises(ConfigError, match="unknown method"):
        from mtbrl.pipeline.stage2 import build_algorithm

        build_algorithm(dataclasses.replace(cfg, method="bogus"), ".", ".", [], [])


def test_device_settings_are_checked_and_gpu_requests_follow_the_device(ray_session):
    from mtbrl.pipeline.runtime import gpu_request, task_device

    base = load_preset("tiny", "HalfCheetahVel")
    with pytest.raises(ConfigError, match="device must be auto, cpu, cuda or cuda:N"):
        base.replace({"device": "gpu"})
    with pytest.raises(ConfigError, match="NCCL needs a whole GPU per Train worker"):
        base.replace({"stage2.num_workers": 2, "stage2.gpus_per_worker": 0.5})
    assert base.replace({"stage2.gpus_per_worker": 0.25}).stage2.gpus_per_worker == 0.25
    paper = load_preset("paper", "HalfCheetahVel")
    assert paper.device == "auto" and paper.stage2.gpus_per_worker == 1
    assert paper.teachers.num_gpus > 0 and paper.teachers.tasks_per_worker is None
    has_gpu = ray_session.cluster_resources().get("GPU", 0) > 0
    if not has_gpu:  # this machine: a preset sized for a GPU runs on the CPUs
        assert gpu_request(1.0, "auto", "stage2.gpus_per_worker") == 0.0
        with pytest.raises(ConfigError, match="has no GPU"):
            gpu_request(1.0, "cuda", "stage2.gpus_per_worker")
    assert gpu_request(1.0, "cpu", "k") == 0.0 and gpu_request(0.0, "auto", "k") == 0.0
    with pytest.raises(ConfigError, match="k is 0"):
        gpu_request(0.0, "cuda", "k")
    assert task_device("cpu") == torch.device("cpu")

    @ray_session.remote(num_cpus=0)
    def device_in_a_task():
        from mtbrl.pipeline.runtime import task_device

        return str(task_device("auto"))

    assert ray_session.get(device_in_a_task.remote()) == "cpu"  # no GPU asked, none used


def test_teachers_are_batched_by_default_only_on_a_gpu():
    from mtbrl.pipeline.teachers import group_size

    teachers = load_preset("paper", "HalfCheetahVel").teachers
    assert group_size(teachers, 30, gpus=1.0) == 30
    assert group_size(teachers, 30, gpus=0.0) == 1
    assert group_size(dataclasses.replace(teachers, tasks_per_worker=5), 30, gpus=1.0) == 5
