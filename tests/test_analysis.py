"""mtbrl.analysis: aggregation checked against numbers computed by hand, missing runs and bad
files as one clear error, `mtbrl plot`, and every notebook in analysis/ executed with nbclient on
the results of a real tiny_all sweep.

The notebooks run on the Jupyter kernel named "python3"; jupyter_client starts a kernel spec
whose argv[0] is "python" with this interpreter (sys.executable), which is what the venv's
ipykernel installs. If the kernel is missing:
`.venv/bin/python -m ipykernel install --sys-prefix --name python3`."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mtbrl.analysis import (MissingRunsError, learning_curves, load_results, make_figures,
                            per_seed, plot_figure, smooth, t_quantile)
from mtbrl.analysis.cli import add_plot_parser
from mtbrl.errors import DataError
from mtbrl.pipeline.results import to_table, write_table

REPO = Path(__file__).resolve().parents[1]
T_975_1 = 12.7062047  # Student t, 97.5% quantile, 1 degree of freedom
PNG = b"\x89PNG\r\n\x1a\n"
# returns[seed][epoch] = the returns on test tasks 0 and 1
RETURNS = {0: [[1.0, 3.0], [4.0, 6.0], [10.0, 12.0]], 1: [[3.0, 5.0], [2.0, 4.0], [20.0, 30.0]]}


def row(method="full", seed=0, epoch=0, task=0, ret=1.0, margin=2.0,
        distribution="HalfCheetahVel") -> dict:
    """One stage-2 results row; `ret` is the mean of episodes 3-5 of its episode_returns."""
    params = {"distribution": distribution, "seed": seed, "data_seed": 0, "method": method}
    if margin != 2.0:  # the preset's margin: a margin run carries the override
        params["distill.margin"] = margin
    return {"experiment": "hand", "trial_id": f"{distribution}-{method}-seed{seed}-m{margin}",
            "kind": "stage2", "method": method, "ablation": "none", "distribution": distribution,
            "preset": "tiny", "seed": seed, "data_seed": 0, "distill.margin": margin,
            "teachers.reward_ensemble.members": 4, "transfer.sac.policy_target_rate": 0.1,
            "params": json.dumps(params), "epoch": epoch,
            "gradient_steps": 100 * (epoch + 1), "split": "test", "task_index": task,
            "return": ret, "episode_returns": None if ret is None else [0.0, 0.0, ret, ret, ret]}


def hand_dicts(methods=("full",), margins=(2.0,)) -> list[dict]:
    """2 seeds x 2 test tasks x 3 epochs of RETURNS per (method, margin), and one epoch 3
    without evaluation."""
    rows = [row(m, s, e, t, RETURNS[s][e][t], g)
            for m in methods for g in margins for s in RETURNS for e in range(3) for t in range(2)]
    return rows + [row("full", 0, 3, -1, None)]


def hand_rows(methods=("full",), margins=(2.0,)) -> pd.DataFrame:
    return to_table(hand_dicts(methods, margins)).to_pandas()


def test_t_quantile_matches_the_table():
    assert t_quantile(1) == pytest.approx(T_975_1, abs=1e-6)
    assert t_quantile(2) == pytest.approx(4.302653, abs=1e-5)
    assert t_quantile(10) == pytest.approx(2.228139, abs=1e-5)
    assert t_quantile(1000) == pytest.approx(1.962339, abs=1e-5)


def test_aggregation_against_hand_computed_numbers():
    rows = hand_rows()
    seeds = per_seed(rows)
    assert seeds["return"].tolist() == [2.0, 5.0, 11.0, 4.0, 3.0, 25.0]  # task means
    assert set(seeds["tasks"]) == {2}  # the task_index -1 row is no evaluation
    stats = learning_curves(rows)
    assert stats["epoch"].tolist() == [0, 1, 2]
    assert stats["mean"].tolist() == [3.0, 4.0, 18.0]
    assert stats["std"].tolist() == pytest.approx([math.sqrt(2), math.sqrt(2), 14 / math.sqrt(2)])
    # 95% CI half-width: t(0.975, n-1) * std / sqrt(n) = 12.706 * |a - b| / 2 for two seeds
    assert stats["ci95"].tolist() == pytest.approx([T_975_1, T_975_1, 7 * T_975_1], rel=1e-6)
    assert stats["n"].tolist() == [2, 2, 2]


def test_one_seed_gives_zero_std_and_ci_not_nan():
    stats = learning_curves(hand_rows().query("seed == 0"))
    assert stats["mean"].tolist() == [2.0, 5.0, 11.0]
    assert stats["std"].tolist() == [0.0, 0.0, 0.0] and stats["ci95"].tolist() == [0.0, 0.0, 0.0]
    assert stats["n"].tolist() == [1, 1, 1]


def test_smoothing_with_and_without_the_current_point():
    s = pd.Series([1.0, 2.0, 3.0, 4.0, 5.0])
    assert smooth(s, 3).tolist() == [1.0, 1.5, 2.0, 3.0, 4.0]
    excluded = smooth(s, 3, include_current=False)
    assert math.isnan(excluded[0]) and excluded[1:].tolist() == [1.0, 1.5, 2.0, 3.0]
    # per seed, over evaluations, before the statistics across seeds (window 2)
    stats = learning_curves(hand_rows(), window=2)
    assert stats["mean"].tolist() == [3.0, 3.5, 11.0]  # seed 0: 2, 3.5, 8; seed 1: 4, 3.5, 14
    assert stats["std"].tolist() == pytest.approx([math.sqrt(2), 0.0, 6 / math.sqrt(2)])
    official = learning_curves(hand_rows(), window=2, include_current=False)
    assert official["epoch"].tolist() == [1, 2]  # epoch 0 has no previous evaluation
    assert official["mean"].tolist() == [3.0, 3.5]  # seed 0: 2, 3.5; seed 1: 4, 3.5


def curve_dicts(evaluations: int, tasks=(0.5, 2.0, 1.0), seeds=(0, 1), method="full",
                kind="stage2") -> list[dict]:
    """`evaluations` evaluations per seed on test tasks `tasks` (HalfCheetahVel goal speeds):
    return = -1000 * goal + 10 * evaluation + seed; the intermediate ones report episode 2 of
    2, the last one episodes 3-5 of 5."""
    rows = []
    for seed in seeds:
        for k in range(evaluations):
            for t, goal in enumerate(tasks):
                ret = -1000.0 * goal + 10.0 * k + seed
                r = row(method, seed, 2 * k + 1, t, ret)
                r["episode_returns"] = ([0.0, 0.0, ret, ret, ret] if k == evaluations - 1
                                        else [0.0, ret])
                r["task"] = json.dumps(goal)
                if kind == "transfer":
                    r.update(kind="transfer", epoch=None, env_steps=100 * k, episode_returns=None)
                rows.append(r)
    return rows


def curve_rows(evaluations: int, **kw) -> pd.DataFrame:
    return to_table(curve_dicts(evaluations, **kw)).to_pandas()


def references_for(tasks=(0.5, 2.0, 1.0)) -> pd.DataFrame:
    return pd.DataFrame([{"distribution": "HalfCheetahVel", "split": "test", "horizon": 1000,
                          "task_index": t, "task": json.dumps(g), "policy": p, "episodes": 1,
                          "seed": 0, "return": -1000.0 * g - (150.0 if p == "random" else 0.0)}
                         for t, g in enumerate(tasks) for p in ("random", "zero")])


def test_smoothing_window_adapts_to_the_evaluations_and_spares_the_last(tmp_path):
    from mtbrl.analysis.figures import SPECS, figure_curves, resolve_window

    spec = SPECS["quickstart"]
    assert resolve_window(spec, curve_rows(10)) is None  # 10 evaluations: no smoothing
    assert resolve_window(spec, curve_rows(40, tasks=(1.0,), seeds=(0,))) == 4
    assert resolve_window(spec, curve_rows(400, tasks=(1.0,), seeds=(0,))) == 30
    assert resolve_window(spec, curve_rows(10), 3) == 3 and resolve_window(spec, curve_rows(10), 0) is None
    transfer = curve_rows(400, tasks=(1.0,), seeds=(0,), kind="transfer")
    assert resolve_window(SPECS["transfer"], transfer, 30) is None  # transfer: never smoothed
    # window 3 over the task means -1166.7 + 10 k + seed: smoothed before, not at the last point
    rows = curve_rows(10)
    curves = figure_curves("main_comparison", rows, window=3, only=["full"])
    seed_mean = -3500.0 / 3 + 0.5
    assert curves["mean"].iloc[-1] == pytest.approx(seed_mean + 90.0)  # the last, unsmoothed
    assert curves["mean"].iloc[-2] == pytest.approx(seed_mean + 70.0)  # mean of k = 6, 7, 8
    path, _ = plot_figure("main_comparison", rows, tmp_path, window=3, only=["full"])
    legend = json.loads((tmp_path / "main_comparison.legend.json").read_text())
    assert legend["window"] == 3 and "trailing mean of 3 evaluations" in legend["caption"]
    assert legend["last"] == {"HalfCheetahVel/full": pytest.approx(seed_mean + 90.0)}
    plot_figure("main_comparison", rows, tmp_path, only=["full"])
    legend = json.loads((tmp_path / "main_comparison.legend.json").read_text())
    assert legend["window"] is None and "smoothing: none" in legend["caption"]
    assert legend["ylabel"] == "average test return (episodes 3-5)"  # the last evaluation's
    assert ("every 2 epochs: episode 2 of 2 on 3 test tasks; after the last epoch: episodes "
            "3-5 of 5 on 3 test tasks") in legend["caption"]
    assert "mean ± std across 2 seeds (band)" in legend["caption"]


def test_reference_lines_and_the_per_task_panel(tmp_path):
    from mtbrl.analysis import figure_tasks

    rows = curve_rows(10)
    path, labels = plot_figure("main_comparison", rows, tmp_path, only=["full"],
                               references=references_for())
    assert labels == ["full model"] and path.read_bytes()[:8] == PNG
    legend = json.loads((tmp_path / "main_comparison.legend.json").read_text())
    assert legend["references"] == ["random", "zero"]
    assert legend["task_order"] == {"HalfCheetahVel": [0, 2, 1]}  # goal 0.5, 1.0, 2.0
    tasks = figure_tasks("main_comparison", rows, only=["full"]).set_index("task_index")
    assert tasks["mean"].tolist() == pytest.approx([-500 + 90.5, -2000 + 90.5, -1000 + 90.5])
    assert tasks["std"].tolist() == pytest.approx([math.sqrt(0.5)] * 3) and set(tasks["n"]) == {2}
    plot_figure("main_comparison", rows, tmp_path, only=["full"])  # a DataFrame: none to draw
    assert json.loads((tmp_path / "main_comparison.legend.json").read_text())["references"] == []


def test_references_are_computed_once_and_stored_in_the_results_folder(tmp_path, monkeypatch):
    from mtbrl.pipeline import references
    from mtbrl.pipeline.references import FILE, ensure_references, reference_returns

    rows = curve_rows(2, tasks=(0.5, 1.5), seeds=(0,))  # preset tiny: 30-step episodes
    refs = ensure_references(tmp_path, rows)
    assert (tmp_path / FILE).exists() and set(refs["horizon"]) == {30}
    for policy in ("random", "zero"):
        got = refs[refs["policy"] == policy].sort_values("task_index")["return"].tolist()
        assert got == reference_returns("HalfCheetahVel", [0.5], policy, horizon=30) + \
            reference_returns("HalfCheetahVel", [1.5], policy, horizon=30, first_index=1)
    assert refs[refs["policy"] == "zero"]["return"].tolist() == pytest.approx([-15.0, -45.0],
                                                                             rel=0.05)
    monkeypatch.setattr(references, "reference_returns", lambda *a, **k: pytest.fail("again"))
    assert ensure_references(tmp_path, rows).equals(refs)  # read back, not computed again
    (tmp_path / "results").mkdir()
    write_table(tmp_path / "results" / "metrics.parquet", to_table(curve_dicts(2, tasks=(0.5, 1.5),
                                                                               seeds=(0,))))
    (tmp_path / "results" / FILE).write_bytes((tmp_path / FILE).read_bytes())
    plot_figure("main_comparison", tmp_path / "results", tmp_path / "out", only=["full"])
    legend = json.loads((tmp_path / "out" / "main_comparison.legend.json").read_text())
    assert legend["references"] == ["random", "zero"]


def test_each_trials_horizon_is_the_one_sweep_json_recorded_not_the_edited_files(tmp_path):
    from mtbrl.envs import get_distribution
    from mtbrl.pipeline.references import evaluated_tasks

    rows = curve_rows(1, tasks=(0.5, 1.5), seeds=(0, 1))  # preset tiny: 30-step episodes
    recorded, other = sorted(rows["trial_id"].unique())
    sweep = tmp_path / "hand.yaml"  # the sweep file, edited after the sweep started
    sweep.write_text("experiment: hand\ndistributions: [HalfCheetahVel]\npreset: tiny\n"
                     "seeds: [0]\nset: {evaluation.horizon: 50}\n")
    (tmp_path / "sweep.json").write_text(json.dumps(
        {"path": str(sweep), "configs_format": 1,
         "configs": {recorded: {"trial_kind": "stage2", "evaluation": {"horizon": 40}}}}))
    tasks = evaluated_tasks(rows, tmp_path)
    assert sorted(set(tasks["horizon"])) == [40, 50]  # a trial without a record: the file's
    assert len(tasks) == 4 and set(tasks["task_index"]) == {0, 1}
    (tmp_path / "sweep.json").write_text(json.dumps(
        {"path": str(sweep), "configs_format": 1,
         "configs": {recorded: {"evaluation": {"horizon": None}}}}))
    own = get_distribution("HalfCheetahVel").horizon  # no horizon set: the distribution's own
    assert sorted(set(evaluated_tasks(rows, tmp_path)["horizon"])) == sorted([50, own])
    assert set(evaluated_tasks(rows)["horizon"]) == {30}  # no folder: the preset's
    for ids in (float("nan"), None):  # rows without trial ids take the sweep file's
        assert set(evaluated_tasks(rows.assign(trial_id=ids), tmp_path)["horizon"]) == {50}
    assert set(evaluated_tasks(rows.drop(columns="trial_id"), tmp_path)["horizon"]) == {50}


def test_figure_with_absent_methods_raises_naming_them(tmp_path):
    rows = hand_rows(methods=("full", "contextual_bcq"))
    with pytest.raises(MissingRunsError, match=r"main_comparison: .*method pearl on HalfCheet"
                       ) as err:
        plot_figure("main_comparison", rows, tmp_path)
    assert "full" not in str(err.value) and err.value.missing == [("HalfCheetahVel", "pearl")]
    with pytest.raises(MissingRunsError) as err:
        plot_figure("ablations", rows, tmp_path)
    assert {v for _, v in err.value.missing} == {"no_relabelling", "no_triplet", "neither"}
    margins = hand_rows(margins=(0.0, 2.0, 4.0))
    with pytest.raises(MissingRunsError, match=r"triplet_margin: missing runs of margin 8 on"):
        plot_figure("triplet_margin", margins, tmp_path)
    with pytest.raises(MissingRunsError, match=r"transfer: no evaluated transfer runs .*mbml_init"):
        plot_figure("transfer", rows, tmp_path)
    assert not list(tmp_path.glob("*.png"))  # never an incomplete figure
    made = make_figures(rows, tmp_path)  # reports, does not raise
    assert set(made.skipped) == {"main_comparison", "ablations", "quickstart", "triplet_margin",
                                 "reward_ensemble", "transfer", "single_task_bcq", "runtime"}
    assert "pearl" in made.skipped["main_comparison"]
    assert "runs of single_task_bcq and transfer runs of sac_scratch" in made.skipped["single_task_bcq"]


def test_figure_files_legend_and_axis_labels(tmp_path):
    rows = hand_rows(methods=("full", "contextual_bcq", "pearl"), margins=(0.0, 2.0, 4.0, 8.0))
    path, labels = plot_figure("main_comparison", rows, tmp_path, window=2)
    assert labels == ["full model", "Contextual BCQ", "PEARL"]
    assert path.read_bytes()[:8] == PNG and path.stat().st_size > 1024
    legend = json.loads((tmp_path / "main_comparison.legend.json").read_text())
    assert legend["values"] == ["full", "contextual_bcq", "pearl"] and legend["seeds"] == 2
    assert legend["xlabel"] == "epochs trained (100 gradient steps each)"
    assert legend["ylabel"] == "average test return (episodes 3-5)"
    # the margin runs carry an override the main comparison does not vary: left out of it
    assert plot_figure("triplet_margin", rows, tmp_path)[1] == ["m = 0", "m = 2", "m = 4", "m = 8"]


def test_truncated_or_missing_results_file_is_one_clear_data_error(tmp_path):
    table = tmp_path / "metrics.parquet"
    write_table(table, to_table([row()]))
    assert len(load_results(tmp_path)) == 1
    table.write_bytes(table.read_bytes()[: table.stat().st_size // 2])
    with pytest.raises(DataError, match="truncated or corrupt") as err:
        load_results(tmp_path)
    assert str(table) in str(err.value)
    with pytest.raises(DataError, match="does not exist") as err:
        load_results(tmp_path / "nowhere")
    assert str(tmp_path / "nowhere" / "metrics.parquet") in str(err.value)
    other = tmp_path / "other.parquet"
    pd.DataFrame({"a": [1]}).to_parquet(other)
    with pytest.raises(DataError, match="not an mtbrl results table") as err:
        load_results(other)
    assert str(other) in str(err.value)


def plot(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(prog="mtbrl")
    add_plot_parser(parser.add_subparsers())
    args = parser.parse_args(["plot", *argv])
    args.func(args)


def test_plot_window_option():
    parser = argparse.ArgumentParser(prog="mtbrl")
    add_plot_parser(parser.add_subparsers())
    assert parser.parse_args(["plot", "r"]).window == "auto"
    assert parser.parse_args(["plot", "r", "--window", "0"]).window == 0
    assert parser.parse_args(["plot", "r", "--window", "12"]).window == 12
    with pytest.raises(SystemExit):
        parser.parse_args(["plot", "r", "--window", "thirty"])


def test_plot_command(tmp_path, capsys):
    results = tmp_path / "results" / "hand"
    write_table(results / "metrics.parquet", to_table(hand_dicts(("full", "contextual_bcq"))))
    with pytest.raises(MissingRunsError, match="method pearl"):  # main() prints it, exits 2
        plot([str(results), "--figure", "main_comparison"])
    with pytest.raises(DataError, match="no figure could be drawn"):  # nothing drawn: exit 2
        plot([str(results)])
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 8 and all(": skipped: " in line for line in lines)
    assert lines[-1].startswith("runtime: skipped: ") and "trials.parquet" in lines[-1]


@pytest.fixture(scope="module")
def tiny_all_results(tiny_data, tiny_teachers, tiny_root) -> Path:
    """A real tiny_all sweep (every method, margins, transfer with and without the ensemble)."""
    from mtbrl.pipeline.sweep import run_sweep

    run_sweep(REPO / "tune_configs" / "tiny_all.yaml", tiny_root, show=False)
    return tiny_root / "results" / "tiny_all"


def python3_kernel() -> None:
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        spec = KernelSpecManager().get_kernel_spec("python3")
    except NoSuchKernel:
        pytest.fail("no Jupyter kernel 'python3': run "
                    "`.venv/bin/python -m ipykernel install --sys-prefix --name python3`")
    exe = spec.argv[0]
    assert exe in ("python", "python3") or Path(exe).resolve() == Path(sys.executable).resolve(), \
        f"kernel 'python3' runs {exe}, not this interpreter {sys.executable}"


EXPECTED = {  # notebook -> {figure: curve values}
    "main_comparison": {"main_comparison": ["full", "contextual_bcq", "pearl"]},
    "ablations": {"ablations": ["full", "no_relabelling", "no_triplet", "neither"]},
    "triplet_margin": {"triplet_margin": [0.0, 2.0, 4.0, 8.0]},
    "transfer": {"reward_ensemble": [True, False],
                 "transfer": ["mbml_init", "sac_scratch", "sac_variant"]},
    "single_task_bcq": {"single_task_bcq": ["single_task_bcq", "sac_scratch"]},
    "runtime": {},
}
LABELS = {"single_task_bcq": ["single-task BCQ (one training task's teacher)",
                             "SAC trained on each test task"],
          "main_comparison": ["full model", "Contextual BCQ", "PEARL"],
          "ablations": ["full model", "no transition relabelling", "no triplet loss", "neither"],
          "triplet_margin": ["m = 0", "m = 2", "m = 4", "m = 8"],
          "reward_ensemble": ["with reward ensemble", "one reward network"],
          "transfer": ["SAC initialised by the multi-task policy", "SAC from scratch",
                       "SAC variant (J.2)"]}


@pytest.mark.timeout(1200)
@pytest.mark.parametrize("notebook", list(EXPECTED))
def test_notebook_runs_on_a_real_sweep(notebook, tiny_all_results, tmp_path, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    python3_kernel()
    out = tmp_path / "figures"
    monkeypatch.setenv("MTBRL_RESULTS", str(tiny_all_results))
    monkeypatch.setenv("MTBRL_FIGURES", str(out))
    nb = nbformat.read(REPO / "analysis" / f"{notebook}.ipynb", as_version=4)
    NotebookClient(nb, kernel_name="python3", timeout=600,
                   resources={"metadata": {"path": str(REPO / "analysis")}}).execute()
    shown = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
             if "image/png" in o.get("data", {})]
    assert len(shown) == len(EXPECTED[notebook])
    for figure, values in EXPECTED[notebook].items():
        png = out / f"{figure}.png"
        assert png.read_bytes()[:8] == PNG and png.stat().st_size > 1024, png
        legend = json.loads((out / f"{figure}.legend.json").read_text())
        assert legend["values"] == values and legend["labels"] == LABELS[figure]
        assert legend["distributions"] == ["HalfCheetahVel"]
    if notebook == "runtime":
        table = pd.read_csv(out / "runtime.csv")
        stage2 = table[table["kind"] == "stage2"]
        assert list(stage2["method"]) == ["full", "contextual_bcq", "pearl", "no_relabelling",
                                          "no_triplet", "neither", "single_task_bcq"]
        assert (stage2["wall_h"] > 0).all() and (stage2["total_h"] > stage2["wall_h"]).all()
        assert "Table 10" in (out / "runtime.md").read_text()


def test_single_task_figure_compares_like_with_like():
    """Appendix G's bars are one comparison: the tasks both were run on, one preset, one split."""
    from mtbrl.analysis.single_task import single_task_table

    def rows(kind, method, x, tasks, preset="paper", split="test"):
        return [{"kind": kind, "method": method, "trial_id": f"{method}-{preset}", "seed": 0,
                 "distribution": "HumanoidDir", "preset": preset, "split": split, "task_index": i,
                 "task": str(i), "epoch": 0.0 if x == "epoch" else np.nan,
                 "env_steps": 100.0 if x == "env_steps" else np.nan, "return": 10.0 * i}
                for i in tasks]

    teacher = rows("stage2", "single_task_bcq", "epoch", [0, 1, 2])
    table = single_task_table(pd.DataFrame(teacher + rows("transfer", "sac_scratch", "env_steps", [1, 2])))
    assert sorted(set(table["task_index"])) == [1, 2] and len(table) == 4
    with pytest.raises(DataError, match="share no evaluated task"):
        single_task_table(pd.DataFrame(teacher + rows("transfer", "sac_scratch", "env_steps", [5])))
    with pytest.raises(DataError, match=r"mix presets \['paper', 'tiny'\]"):
        single_task_table(pd.DataFrame(teacher + rows("transfer", "sac_scratch", "env_steps", [1],
                                                      preset="tiny")))


def test_transfer_trial_without_mbml_init_trains_no_policy(tiny_all_results):
    """Appendix G's SAC per test task reads no policy: its transfer trial trains none."""
    rows = load_results(tiny_all_results)
    sac_only = rows[(rows["kind"] == "transfer") & rows["params"].str.contains('"transfer.methods"')]
    assert set(sac_only["method"]) == {"sac_scratch"}
    assert all("policy" not in json.loads(h) for h in sac_only["artifact_hashes"])
    others = rows[(rows["kind"] == "transfer") & ~rows["params"].str.contains('"transfer.methods"')]
    assert all("policy" in json.loads(h) for h in others["artifact_hashes"])


def test_plot_command_on_a_real_sweep(tiny_all_results, tmp_path, capsys):
    from mtbrl.pipeline.references import FILE, read_references

    plot([str(tiny_all_results), "--out", str(tmp_path)])
    lines = dict(line.split(": ", 1) for line in capsys.readouterr().out.strip().splitlines())
    for name in ("main_comparison", "ablations", "quickstart", "triplet_margin"):
        assert lines[name] == str(tmp_path / f"{name}.png")
    assert lines["runtime"] == str(tmp_path / "runtime.md")
    refs = read_references(tiny_all_results)  # stored beside the results, both policies per task
    assert (tiny_all_results / FILE).exists()
    assert sorted(refs.groupby("policy")["task_index"].apply(sorted).tolist()) == [[0, 1], [0, 1]]
    rows = load_results(tiny_all_results)
    for name in ("quickstart", "transfer"):
        legend = json.loads((tmp_path / f"{name}.legend.json").read_text())
        assert legend["references"] == ["random", "zero"], name
    legend = json.loads((tmp_path / "quickstart.legend.json").read_text())
    stage2 = rows[(rows["kind"] == "stage2") & (rows["task_index"] >= 0)]
    for method in ("full", "contextual_bcq", "neither"):  # the last point is the last evaluation
        runs = stage2[(stage2["method"] == method) & (stage2["params"].map(
            lambda p: set(json.loads(p)) == {"distribution", "seed", "data_seed", "method"}))]
        last = runs[runs["epoch"] == runs["epoch"].max()]["return"].mean()
        assert legend["last"][f"HalfCheetahVel/{method}"] == pytest.approx(last)
    # appendix G: the teacher of training task 0 on each test task against SAC trained on each
    assert lines["single_task_bcq"] == str(tmp_path / "single_task_bcq.png")
    legend = json.loads((tmp_path / "single_task_bcq.legend.json").read_text())
    drawn = {(r["bar"], r["task_index"]): r["mean"] for r in legend["per_task"]}
    teacher = stage2[stage2["method"] == "single_task_bcq"].groupby("task_index")["return"].mean()
    sac = rows[(rows["kind"] == "transfer") & (rows["method"] == "sac_scratch")]
    sac = sac[sac["env_steps"] == sac["env_steps"].max()].groupby("task_index")["return"].mean()
    assert len(teacher) == 2 and len(sac) == 1  # tiny transfer runs 1 test task: compare on it
    assert drawn == pytest.approx({**{("single_task_bcq", i): teacher[i] for i in sac.index},
                                   **{("sac_scratch", i): v for i, v in sac.items()}})
    assert [r["policy"] for r in legend["summary"]] == ["single-task BCQ (one training task's teacher)",
                                                       "SAC trained on each test task"]
