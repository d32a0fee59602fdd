"""Stage 1 through Ray: artifacts per task, the content-hash cache, resume after a kill."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import torch

from mtbrl.pipeline.artifacts import ArtifactStore
from mtbrl.pipeline.collect import task_file, task_seed
from mtbrl.pipeline.teachers import run_teachers, train_task_teachers


def test_stage_produces_artifacts_for_each_task(tiny_teachers, tiny_root):
    store = ArtifactStore(tiny_root)
    assert [s["task_index"] for s in tiny_teachers] == [0, 1]
    for s in tiny_teachers:
        assert set(s["keys"]) == {"bcq", "reward_ensemble"}  # HalfCheetahVel: reward differs only
        for kind, key in s["keys"].items():
            state, meta = store.load(kind, key)
            assert meta["task_index"] == s["task_index"] and meta["steps"] > 0
            assert meta["history"][-1]["step"] == meta["steps"]


def test_second_run_finds_everything_in_the_cache(tiny_teachers, tiny_cfg, tiny_data, tiny_root):
    store = ArtifactStore(tiny_root)
    before = {(k, key): (store.dir(k, key) / "model.pt").stat().st_mtime_ns
              for s in tiny_teachers for k, key in s["keys"].items()}
    again = run_teachers(tiny_cfg, tiny_data[0], tiny_root, show=False)
    assert all(s["trained"] == [] for s in again)
    assert [s["keys"] for s in again] == [s["keys"] for s in tiny_teachers]
    after = {(k, key): (store.dir(k, key) / "model.pt").stat().st_mtime_ns
             for s in again for k, key in s["keys"].items()}
    assert before == after


def test_changed_config_retrains_only_that_component(tiny_teachers, tiny_cfg, tiny_data, tiny_root):
    cfg = tiny_cfg.replace({"teachers.reward_ensemble.steps": 150})
    result = train_task_teachers("HalfCheetahVel", 0, 0.0, task_file(tiny_data[0], 0), cfg.teachers,
                                 task_seed(cfg.data_seed, 0), tiny_root)
    assert result["trained"] == ["reward_ensemble"] and result["cached"] == ["bcq"]
    assert result["keys"]["bcq"] == tiny_teachers[0]["keys"]["bcq"]
    assert result["keys"]["reward_ensemble"] != tiny_teachers[0]["keys"]["reward_ensemble"]


KILLABLE = """
import sys, torch
torch.set_num_threads(1)
from mtbrl.config import load_preset
from mtbrl.pipeline.teachers import train_task_teachers
cfg = load_preset("tiny", "HalfCheetahVel").replace(
    {"teachers.bcq.steps": 1500, "teachers.checkpoint_every": 50})
train_task_teachers("HalfCheetahVel", 0, 0.0, sys.argv[1], cfg.teachers, 7, sys.argv[2])
"""


def test_killed_teacher_resumes_from_its_checkpoint(tiny_data, tmp_path, tiny_cfg):
    torch.set_num_threads(1)
    data = str(task_file(tiny_data[0], 0))
    cfg = tiny_cfg.replace({"teachers.bcq.steps": 1500, "teachers.checkpoint_every": 50})
    killed_root = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", KILLABLE, data, str(killed_root)],
                            env={**os.environ, "PYTHONPATH": os.getcwd()})
    ckpts = killed_root / "artifacts" / "bcq_group"
    deadline = time.time() + 120
    while time.time() < deadline and not list(ckpts.glob("*/checkpoint.pt")):
        time.sleep(0.05)
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    ckpt = list(ckpts.glob("*/checkpoint.pt"))
    assert ckpt, "the teacher wrote a checkpoint before it was killed"
    assert not list((killed_root / "artifacts" / "bcq").glob("*/model.pt")), "killed before the end"
    saved_step = torch.load(ckpt[0], weights_only=False)["trainer"]["steps"]
    assert 0 < saved_step < 1500

    resumed = train_task_teachers("HalfCheetahVel", 0, 0.0, data, cfg.teachers, 7, killed_root)
    assert resumed["resumed_from_step"]["bcq"] == saved_step
    straight = train_task_teachers("HalfCheetahVel", 0, 0.0, data, cfg.teachers, 7, tmp_path / "straight")
    assert straight["resumed_from_step"]["bcq"] == 0
    a, meta_a = ArtifactStore(killed_root).load("bcq", resumed["keys"]["bcq"])
    b, _ = ArtifactStore(tmp_path / "straight").load("bcq", straight["keys"]["bcq"])
    assert a["steps"] == b["steps"] == 1500 and meta_a["resumed_from_step"] == saved_step
    for name in ("critic", "actor", "vae", "critic_target"):
        for key in a[name]:
            torch.testing.assert_close(a[name][key], b[name][key], rtol=0, atol=0)


def test_a_setting_added_later_keeps_the_keys_of_what_was_made_before_it():
    """The teachers' artifact keys and a run's config hash of the quickstart preset, as they were
    before `vae_precision` existed (2026-12-18; `distill.policy_z`: 2026-12-24): a new setting at its default (configio.LATER)
    leaves them where they were, so workspaces keep their teachers and trials; set, it moves them."""
    from mtbrl.config import load_preset
    from mtbrl.pipeline.teachers import component_keys

    # the option at its default everywhere (the quickstart preset itself now sets it for
    # Contextual BCQ, which moves its stage-2 keys once, as any preset change does)
    cfg = load_preset("quickstart", "HalfCheetahVel").replace({"contextual_bcq.vae_precision": "fp32"})
    group = [("f" * 64, 0), ("e" * 64, 1)]
    assert component_keys(cfg.teachers, "f" * 64, 0, "HalfCheetahVel", group) == {
        "bcq": "9591983fdb781581", "reward_ensemble": "7a949c6806fd6b01"}
    sections = ("distribution", "teachers", "contextual_bcq", "distill")
    assert cfg.section_hash(*sections) == "327158cbd921e902"
    bf16 = cfg.replace({"teachers.bcq.vae_precision": "bf16", "contextual_bcq.vae_precision": "bf16"})
    assert component_keys(bf16.teachers, "f" * 64, 0, "HalfCheetahVel", group)["bcq"] != "9591983fdb781581"
    assert bf16.section_hash(*sections) != "327158cbd921e902"
    assert cfg.replace({"distill.policy_z": "mean"}).section_hash(*sections) != "327158cbd921e902"


def test_select_best_by_online_return_keeps_each_members_best_evaluated_state(tiny_data, tmp_path,
                                                                             tiny_cfg):
    """`teachers.bcq.select_best_by_online_return` (the official code's model selection) on a
    batched group of two teachers: each stored teacher is the state whose online return was the
    best of its evaluations (every `eval_every` steps and at the end), and scores it again."""
    from mtbrl.algos.bcq import BCQ
    from mtbrl.envs import get_distribution
    from mtbrl.pipeline.teachers import evaluate_bcq, train_teachers

    torch.set_num_threads(1)
    data = [task_file(tiny_data[0], i) for i in (0, 1)]
    tasks, seeds, horizon = [0.0, 1.0], [7, 8], 40
    spec = get_distribution("HalfCheetahVel")

    def run(select: bool, steps: int, root):
        cfg = tiny_cfg.replace({"teachers.bcq.steps": steps, "teachers.bcq.eval_every": 40,
                                "teachers.bcq.eval_episodes": 1,
                                "teachers.bcq.select_best_by_online_return": select}).teachers
        made = train_teachers("HalfCheetahVel", [0, 1], tasks, data, cfg, seeds, root,
                              horizon=horizon)
        out = []
        for m, summary in enumerate(made):
            state, meta = ArtifactStore(root).load("bcq", summary["keys"]["bcq"])
            agent = BCQ(spec.obs_dim, spec.act_dim, spec.max_action, cfg.bcq)
            agent.load_state_dict(state)
            # the selection's episodes: the group's first seed, one episode
            out.append((meta.get("best_return"),
                        evaluate_bcq(agent, "HalfCheetahVel", tasks[m], 1, horizon, seeds[0])))
        return out

    selected = run(True, 120, tmp_path / "selected")
    plain = {steps: run(False, steps, tmp_path / f"plain{steps}") for steps in (40, 80, 120)}
    for m, (best, again) in enumerate(selected):
        assert best is not None and again == best  # the stored state is the one that scored it
        candidates = [plain[steps][m][1] for steps in (40, 80, 120)]  # the states it evaluated
        assert plain[120][m][0] is None  # no selection: the final state, no best_return
        assert best == max(candidates), (m, best, candidates)
