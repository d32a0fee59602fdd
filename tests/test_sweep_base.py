"""A sweep file's `base:`: a file that runs the settings of another on other seeds or another
schedule names it instead of repeating its `set:` block (pipeline/sweep.py, sweep_mapping)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from mtbrl.errors import ConfigError
from mtbrl.pipeline.sweep import load_sweep

REPO = Path(__file__).resolve().parents[1]
TINY = yaml.safe_load((REPO / "tune_configs" / "tiny.yaml").read_text())
BASE = {**TINY, "experiment": "base_run", "seeds": [0, 1], "set": {"stage2.epochs": 3,
                                                                   "distill.beta": 0.2}}


def write_yaml(path: Path, data: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_based_file_takes_the_base_keys_merges_set_and_names_its_own_experiment(tmp_path):
    write_yaml(tmp_path / "base.yaml", BASE)
    child = write_yaml(tmp_path / "child.yaml", {
        "base": "base.yaml", "set": {"distill.beta": 0.3}, "data_seeds": [1],
        "grid": {"method": {"grid_search": ["full"]}}})
    spec = load_sweep(child)
    assert spec.experiment == "child"  # never the base's results folder
    assert spec.seeds == [0, 1] and spec.data_seeds == [1] and spec.preset == "tiny"
    assert spec.set == {"stage2.epochs": 3, "distill.beta": 0.3}
    flat = {k: v for k, v in BASE.items() if k != "experiment"}
    flat.update(set={"stage2.epochs": 3, "distill.beta": 0.3}, data_seeds=[1],
                grid={"method": {"grid_search": ["full"]}})
    same = load_sweep(write_yaml(tmp_path / "flat" / "child.yaml", flat))
    assert [(t.name, t.cfg) for t in spec.trials()] == [(t.name, t.cfg) for t in same.trials()]
    assert len(spec.trials()) == 2 and all(t.cfg.distill.beta == 0.3 for t in spec.trials())
    # a base of a base, named relative to the file's own folder; 'grids' replaces 'grid'
    grand = write_yaml(tmp_path / "more" / "grand.yaml", {
        "base": "../child.yaml", "grids": [{"method": "neither"}, {"method": "full"}]})
    spec = load_sweep(grand)
    assert spec.experiment == "grand" and spec.set["distill.beta"] == 0.3
    assert sorted(t.cfg.method for t in spec.trials()) == ["full", "full", "neither", "neither"]
    back = load_sweep(write_yaml(tmp_path / "more" / "back.yaml", {"base": "grand.yaml",
                                                                   "grid": {"method": "full"}}))
    assert [t.cfg.method for t in back.trials()] == ["full", "full"]  # grid replaces grids


def test_a_based_file_replaces_the_distributions_and_an_empty_key_inherits(tmp_path):
    write_yaml(tmp_path / "base.yaml", {**BASE, "description": "the base's own experiment"})
    (tmp_path / "child.yaml").write_text("base: base.yaml\ndistribution: AntDir\nset:\ngrid:\n")
    spec = load_sweep(tmp_path / "child.yaml")
    assert spec.distributions == ["AntDir"]  # not the base's `distributions`
    assert spec.set == BASE["set"] and spec.grids == [BASE["grid"]]  # empty keys are not given
    assert spec.description == ""  # a description is of its own file, as the experiment is


@pytest.mark.parametrize("child,message", [
    ({"base": "missing.yaml"}, r"child\.yaml: 'base' missing\.yaml: no sweep file .*missing\.yaml"),
    ({"base": ["base.yaml"]}, r"child\.yaml: 'base' must name a sweep file"),
    ({"base": "child.yaml"}, r"child\.yaml: 'base' child\.yaml leads back to .*child\.yaml"),
    ({"base": "loop.yaml"}, r"loop\.yaml: 'base' child\.yaml leads back to .*child\.yaml"),
    ({"base": "typo.yaml"}, r"typo\.yaml: unknown key 'sett'"),
    ({"base": "preset.yaml"}, r"child\.yaml \(with base .*preset\.yaml\): preset must be one of"),
    ({"base": "preset.yaml", "preset": "tiny", "set": {"distill.margn": 1.0}},
     r"child\.yaml \(with base .*preset\.yaml\): set: unknown key 'distill\.margn'"),
])
def test_a_bad_base_is_one_error_naming_the_file_that_is_wrong(tmp_path, child, message):
    write_yaml(tmp_path / "base.yaml", BASE)
    write_yaml(tmp_path / "loop.yaml", {"base": "child.yaml"})
    write_yaml(tmp_path / "typo.yaml", {**BASE, "sett": {}})
    write_yaml(tmp_path / "preset.yaml", {**BASE, "preset": "tyni"})
    with pytest.raises(ConfigError, match=message):
        load_sweep(write_yaml(tmp_path / "child.yaml", child))


def test_quickstart_on_another_distribution_copies_a_based_file_resolved(tmp_path):
    from mtbrl.pipeline.quickstart import distribution_sweep

    write_yaml(tmp_path / "sweeps" / "base.yaml", BASE)
    child = write_yaml(tmp_path / "sweeps" / "child.yaml", {"base": "base.yaml"})
    path, spec = distribution_sweep(child, "AntDir", tmp_path / "ws")
    assert path.parent == tmp_path / "ws" / "runs" / "quickstart"  # away from base.yaml
    assert "base" not in yaml.safe_load(path.read_text())
    assert spec.experiment == "child-AntDir" and spec.distributions == ["AntDir"]
    assert spec.seeds == [0, 1] and spec.set == BASE["set"]


def test_the_shipped_halfcheetahvel_8k_file_runs_quickstart_8k_settings_on_data_seed_0():
    one = load_sweep(REPO / "tune_configs" / "quickstart_halfcheetahvel_8k.yaml")
    three = load_sweep(REPO / "tune_configs" / "quickstart_8k.yaml")
    assert yaml.safe_load((REPO / "tune_configs" / "quickstart_halfcheetahvel_8k.yaml")
                          .read_text())["base"] == "quickstart_8k.yaml"
    assert one.set == three.set and one.data_seeds == [0] and one.experiment != three.experiment
    expected = {t.name: one.placed(t.cfg) for t in three.trials()}  # its own scheduling
    ours = {t.name: t.cfg for t in one.trials()}
    assert ours and all(expected[name] == cfg for name, cfg in ours.items())
