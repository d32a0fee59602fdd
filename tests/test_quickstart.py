"""`mtbrl quickstart` on the tiny preset: a line per stage, the final table with a random row, the
figures (their last points, reference lines and protocol agreeing with the table), and a second
run that resumes (finds every trial finished, trains nothing again); the quickstart preset's
evaluation cadence."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import yaml

from mtbrl.config import load_preset
from mtbrl.errors import ConfigError, TaskError
from mtbrl.pipeline.prior_mean import FILE as PRIOR_FILE, evaluate_last, read_prior_mean, trial_dir
from mtbrl.pipeline.quickstart import (PRIOR_ROW, final_table, reference_returns, run_quickstart,
                                      stages_table)
from mtbrl.pipeline.tune_job import TRIAL_STARTS


def test_final_table_by_hand():
    # a method that reported first is still listed in Table 10's order, after full
    rows = [{"kind": "stage2", "method": "neither", "trial_id": "n0", "seed": 0, "epoch": 0,
             "task_index": 0, "return": -7.0, "first_episode_return": -8.0}]
    for seed, ret in ((0, -10.0), (1, -20.0)):
        for epoch in (0, 1):
            for task in (0, 1):
                rows.append({"kind": "stage2", "method": "full", "trial_id": f"t{seed}", "seed": seed,
                             "epoch": epoch, "task_index": task, "return": ret * (epoch + 1) + task,
                             "first_episode_return": -100.0})
    rows.append({"kind": "stage2", "method": "full", "trial_id": "t0", "seed": 0, "epoch": 1,
                 "task_index": -1, "return": np.nan, "first_episode_return": np.nan})
    table = final_table(pd.DataFrame(rows), {"random policy": [-50.0, -70.0],
                                             "zero action": [-40.0, -42.0]}).splitlines()
    # last epoch: seed 0 -> mean(-20, -19) = -19.5, seed 1 -> mean(-40, -39) = -39.5
    assert table[2] == "| full | 2 | -29.5 ± 10.0 | -100.0 | 2 |"
    assert table[3] == "| neither | 1 | -7.0 ± 0.0 | -8.0 | 1 |"
    assert table[4] == "| random policy | - | -60.0 | - | - |"
    assert table[5] == "| zero action | - | -41.0 | - | - |"
    prior = pd.DataFrame({"seed": [0, 0, 1, 1], "return": [-30.0, -32.0, -50.0, -52.0],
                          "first_episode_return": [-60.0] * 4})
    with_prior = final_table(pd.DataFrame(rows), {"random policy": [-50.0]}, prior).splitlines()
    assert with_prior[4] == f"| {PRIOR_ROW} | 2 | -41.0 ± 10.0 | -60.0 | - |"
    assert with_prior[5] == "| random policy | - | -50.0 | - | - |"
    # a sweep over data seeds runs one stage-2 seed on each: every (seed, data seed) is a run
    runs = pd.DataFrame([{"kind": "stage2", "method": "full", "trial_id": f"d{d}", "seed": 0,
                          "data_seed": d, "epoch": 0, "task_index": 0, "return": -10.0 * d,
                          "first_episode_return": -5.0} for d in (1, 3)])
    prior = pd.DataFrame({"seed": [0, 0], "data_seed": [1, 3], "return": [-40.0, -60.0],
                          "first_episode_return": [-1.0, -1.0]})
    by_data_seed = final_table(runs, {}, prior).splitlines()
    assert by_data_seed[2] == "| full | 2 | -20.0 ± 10.0 | -5.0 | 1 |"
    assert by_data_seed[3] == f"| {PRIOR_ROW} | 2 | -50.0 ± 10.0 | -1.0 | - |"
    # and the stages table covers every data seed's tasks
    from types import SimpleNamespace as Made

    made = [Made(collect=[{"episode_returns": [r, 0.0], "final_return": 2 * r}],
                 teachers=[{"bcq_return": 3 * r}]) for r in (1.0, 3.0)]
    assert stages_table(made).splitlines()[2:] == [
        "| SAC data, first episode | 2 (2 data seeds) | 2.0 |",
        "| SAC data, final policy | 2 (2 data seeds) | 4.0 |",
        "| BCQ teachers, own task | 2 (2 data seeds) | 6.0 |"]
    assert stages_table(made[:1]).splitlines()[2] == "| SAC data, first episode | 1 | 1.0 |"


def test_reference_policies_are_seeded_and_per_task():
    a = reference_returns("HalfCheetahVel", [0.5, 2.5], "random", seed=3)
    assert a == reference_returns("HalfCheetahVel", [0.5, 2.5], "random", seed=3) and len(a) == 2
    assert a[1] < a[0] < 0  # a faster goal costs more
    zero = reference_returns("HalfCheetahVel", [0.5, 2.5], "zero")
    # standing still: -|0 - g| per step, no control cost, over the horizon (SPEC: -1000 g in all)
    assert zero == pytest.approx([-0.5 * 1000, -2.5 * 1000], rel=0.02)
    assert zero[0] > a[0] and zero[1] > a[1]
    with pytest.raises(ValueError, match="reference policy must be 'random' or 'zero'"):
        reference_returns("HalfCheetahVel", [0.5], "expert")


def test_quickstart_preset_evaluates_cheaply_and_often_then_fully():
    from mtbrl.pipeline.stage2 import evaluation_protocol, evaluation_tasks

    cfg = load_preset("quickstart", "HalfCheetahVel")
    epochs = cfg.stage2.epochs
    plan = {e: evaluation_protocol(cfg, e, epochs) for e in range(epochs)}
    evaluated = [e for e, p in plan.items() if p is not None]
    assert len(evaluated) >= 10 and evaluated[-1] == epochs - 1
    assert plan[epochs - 1] == cfg.evaluation  # the final table's protocol: episodes 3-5 of 5
    assert (cfg.evaluation.episodes, cfg.evaluation.report_from) == (5, 3)
    cheap = [plan[e] for e in evaluated[:-1]]
    assert all((p.episodes, p.report_from) == (2, 2) for p in cheap)
    assert all(evaluation_tasks(cfg, p) == evaluation_tasks(cfg) for p in cheap)  # all 8 tasks
    assert len(evaluation_tasks(cfg)) == 8
    with pytest.raises(ConfigError, match=r"evaluation.intermediate_report_from must be in 1..evaluation.intermediate_episodes \(2\)"):
        cfg.replace({"evaluation.intermediate_report_from": 3})
    with pytest.raises(ConfigError, match="evaluation.intermediate_episodes must be an integer >= 1, got 0"):
        cfg.replace({"evaluation.intermediate_episodes": 0})


def test_quickstart_runs_end_to_end_and_resumes(ray_session, tiny_data, tiny_teachers, tiny_root,
                                               tmp_path, capsys):
    sweep = tmp_path / "qs.yaml"
    sweep.write_text(yaml.safe_dump({
        "experiment": "qs_tiny", "distributions": ["HalfCheetahVel"], "preset": "tiny", "seeds": [0],
        "children_per_trial": 0,  # as tune_configs/quickstart.yaml: trials evaluate in-process
        "set": {"stage2.epochs": 2, "evaluation.intermediate_episodes": 2},
        # as tune_configs/quickstart.yaml: Contextual BCQ on 2 cores after the others on 1 each
        "cpus_per_worker": {"contextual_bcq": 2},
        "grid": {"method": {"grid_search": ["full", "neither", "contextual_bcq"]}}}))
    table = run_quickstart(tiny_root, sweep)
    out = capsys.readouterr().out
    for stage in ("[1/4] stages 0-1", "[2/4] stage 2: full, neither, contextual_bcq",
                  "[3/4] figures", "[4/4] test returns", "quickstart finished in"):
        assert stage in out
    main, stages, accepted = table.split("\n\n")
    assert accepted.startswith("relabelling (full, 1 trial, epoch 2): ") and "at reward threshold" in accepted
    methods = [line.split("|")[1].strip() for line in main.splitlines()[2:]]
    assert methods == ["full", "contextual_bcq", "neither", PRIOR_ROW, "random policy",
                       "zero action (standing still)"]
    assert [line.split("|")[1].strip() for line in stages.splitlines()[2:]] == [
        "SAC data, first episode", "SAC data, final policy", "BCQ teachers, own task"]
    results = tiny_root / "results" / "qs_tiny"
    assert (results / "final_table.md").read_text() == table + "\n"
    # z at the prior mean: the full trial's last policy on its last evaluation's tasks, protocol
    # and seeds, so that evaluating it as it is gives back its own last evaluation's returns
    prior = read_prior_mean(results)
    full_id = prior["trial_id"].iloc[0]
    assert len(prior) == 2 and set(prior["trial_id"]) == {full_id} and "full" in full_id
    own = evaluate_last(trial_dir(tiny_root, "qs_tiny", full_id), 1, prior_mean=False)
    from mtbrl.analysis import load_results as _load

    last = _load(results).query("trial_id == @full_id and task_index >= 0")
    last = last[last["epoch"] == last["epoch"].max()].sort_values("task_index")
    assert [e.reported_return for e in own] == pytest.approx(last["return"].tolist(), abs=1e-9)
    # `mtbrl evaluate RUN --prior-mean` gives back the table's row: by default it takes the
    # seed of the run's last evaluation
    from mtbrl.cli import main as cli_main

    capsys.readouterr()
    assert cli_main(["evaluate", str(trial_dir(tiny_root, "qs_tiny", full_id)), "--prior-mean",
                     "--draws", "2"]) == 0
    printed = capsys.readouterr().out.splitlines()
    cell = [line.split("|")[3].strip().split(" ")[0] for line in main.splitlines()
            if line.split("|")[1].strip() == PRIOR_ROW][0]
    assert f"return {cell} " in printed[0] and "(the run's last evaluation's)" in printed[0], printed
    # a second draw of the protocol from episode seeds of its own, then their mean and std
    draws = [float(line.split("return ")[1].split(" ")[0]) for line in printed[:2]]
    assert draws[0] != draws[1] and "over 2 draws" in printed[2], printed
    mean = float(printed[2].split("return ")[1].split(" ")[0])
    assert mean == pytest.approx(sum(draws) / 2, abs=0.051), printed
    prior_stamp = (results / PRIOR_FILE).stat().st_mtime_ns
    png = results / "figures" / "quickstart.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from mtbrl.analysis import load_results
    from mtbrl.pipeline.references import read_references

    rows = load_results(results)
    evaluated = rows[rows["task_index"] >= 0]
    episodes = evaluated.groupby("epoch")["episode_returns"].apply(lambda e: {len(x) for x in e})
    assert episodes.to_dict() == {0: {2}, 1: {3}}  # intermediate 2 episodes, the last the full 3
    # the figure's last points are the table's numbers, its reference lines the table's rows
    legend = json.loads((results / "figures" / "quickstart.legend.json").read_text())
    cells = {line.split("|")[1].strip(): line.split("|")[3].strip().split(" ")[0]
             for line in main.splitlines()[2:]}
    for method in ("full", "contextual_bcq", "neither"):
        assert f"{legend['last'][f'HalfCheetahVel/{method}']:.1f}" == cells[method]
    refs = read_references(results)
    assert legend["references"] == ["random", "zero"] and set(refs["task_index"]) == {0, 1}
    assert f"{refs[refs['policy'] == 'random']['return'].mean():.1f}" == cells["random policy"]
    assert f"{refs[refs['policy'] == 'zero']['return'].mean():.1f}" == \
        cells["zero action (standing still)"]
    assert ("evaluated every 1 epoch: episode 2 of 2 on 2 test tasks; after the last epoch: "
            "episodes 2-3 of 3 on 2 test tasks") in legend["caption"]
    runs = tiny_root / "runs" / "sweeps" / "qs_tiny"
    starts = {p.parent.name: p.read_text() for p in runs.glob(f"*/{TRIAL_STARTS}")}
    assert len(starts) == 3
    # each trial held, and set its torch threads to, its own stage2.cpus_per_worker
    held = {name.split("-")[1]: line.split("cpus=")[1].strip() for name, line in starts.items()}
    assert held == {"full": "1", "neither": "1", "contextual_bcq": "2"}
    again = run_quickstart(tiny_root, sweep)
    assert again == table
    assert {p.parent.name: p.read_text() for p in runs.glob(f"*/{TRIAL_STARTS}")} == starts, \
        "the second run resumed: no trial started again"
    assert (results / PRIOR_FILE).stat().st_mtime_ns == prior_stamp, "nor evaluated again"
    # returns stored for another config of the trial are not reused: evaluated again, the same
    import pyarrow as pa
    import pyarrow.parquet as pq

    from mtbrl.pipeline.prior_mean import SCHEMA, ensure_prior_mean

    stale = prior.assign(config_hash="another config").assign(**{"return": 0.0})
    pq.write_table(pa.Table.from_pandas(stale, schema=SCHEMA, preserve_index=False), results / PRIOR_FILE)
    redone = ensure_prior_mean(tiny_root, results, load_results(results))
    assert redone["config_hash"].tolist() == prior["config_hash"].tolist()
    assert redone["return"].tolist() == pytest.approx(prior["return"].tolist(), abs=1e-9)


@pytest.mark.timeout(900)
def test_quickstart_on_another_distribution(ray_session, tmp_path, capsys):
    """`mtbrl quickstart --distribution UmazeGoal-M`: the same sweep, stages 0-1 made for that
    distribution, its own results folder, the figure and table of its test tasks."""
    sweep = tmp_path / "qs.yaml"
    sweep.write_text(yaml.safe_dump({
        "experiment": "qs_tiny", "distributions": ["HalfCheetahVel"], "preset": "tiny", "seeds": [0],
        "children_per_trial": 0,  # as tune_configs/quickstart.yaml: trials evaluate in-process
        "set": {"stage2.epochs": 1},
        "grid": {"method": {"grid_search": ["full", "contextual_bcq", "neither"]}}}))
    root = tmp_path / "workspace"
    table = run_quickstart(root, sweep, distribution="UmazeGoal-M")
    out = capsys.readouterr().out
    assert "[1/4] stages 0-1: SAC data collection and BCQ teachers for UmazeGoal-M" in out
    assert "[4/4] test returns on UmazeGoal-M's test tasks" in out
    results = root / "results" / "qs_tiny-UmazeGoal-M"
    assert (results / "final_table.md").read_text() == table + "\n"
    legend = json.loads((results / "figures" / "quickstart.legend.json").read_text())
    assert legend["distributions"] == ["UmazeGoal-M"]
    derived = yaml.safe_load((root / "runs" / "quickstart" / "qs_tiny-UmazeGoal-M.yaml").read_text())
    assert derived["distributions"] == ["UmazeGoal-M"] and derived["grid"] == yaml.safe_load(
        sweep.read_text())["grid"]
    assert [p.name for p in (root / "data").iterdir()][0].startswith("UmazeGoal-M-")
    with pytest.raises(TaskError, match="unknown distribution 'Cheetah'"):
        run_quickstart(root, sweep, distribution="Cheetah")


def test_quickstart_names_a_missing_sweep_file(tmp_path):
    with pytest.raises(ConfigError, match=r"qs\.yaml: quickstart sweep file not found"):
        run_quickstart(tmp_path, tmp_path / "qs.yaml")
