"""The paper preset equals ../shared/SPEC.md number by number (no test runs it); the other
presets load for every distribution and keep its constants; configs reject unknown keys and wrong types."""

from __future__ import annotations

import pytest
import yaml

from mtbrl.config import CAPPED, distribution_constants, dump_yaml, load_preset, load_yaml, preset_path
from mtbrl.envs import DISTRIBUTIONS
from mtbrl.errors import ConfigError

# SPEC.md, "Task distributions" (Table 9) and "Stage 0"
INTERACTIONS = {"HalfCheetahVel": 60_000, "AntDir": 200_000, "AntGoal": 300_000, "WalkerParam": 300_000,
                "HumanoidDir-M": 600_000, "HumanoidDir": 600_000, "UmazeGoal-M": 30_000}
SAC_STEPS = {"HalfCheetahVel": 60_000, "AntDir": 600_000, "AntGoal": 600_000, "WalkerParam": 400_000,
             "HumanoidDir-M": 600_000, "HumanoidDir": 600_000, "UmazeGoal-M": 60_000}
# SPEC.md, "Stage 1": BCQ training length in the official code; "Fidelity": HumanoidDir (original) 125K
BCQ_STEPS = {"HalfCheetahVel": 50_000, "UmazeGoal-M": 50_000, "AntGoal": 100_000, "WalkerParam": 100_000,
             "AntDir": 125_000, "HumanoidDir-M": 250_000, "HumanoidDir": 125_000}
# SPEC.md, "Stage 2": reward ensemble thresholds
# SPEC.md, "Fidelity" (Batch PEARL): num_trans_context; kl_lambda 1.0 for AntGoal, 0.1 elsewhere
PEARL_CONTEXT = {"HalfCheetahVel": 100, "WalkerParam": 100, "AntDir": 256, "AntGoal": 256,
                 "HumanoidDir-M": 256, "HumanoidDir": 256, "UmazeGoal-M": 128}
# SPEC.md, "Fidelity" (Transfer): the official transfer curves' lengths (WalkerParam: 390 epochs of
# 1K env steps); UmazeGoal-M had none and keeps the paper text's 200K
TRANSFER_STEPS = {"HalfCheetahVel": 50_000, "AntDir": 350_000, "AntGoal": 350_000, "WalkerParam": 390_000,
                  "HumanoidDir-M": 350_000, "HumanoidDir": 350_000, "UmazeGoal-M": 200_000}
THRESHOLDS = {"AntDir": 0.1, "AntGoal": 0.1, "WalkerParam": 0.1, "HumanoidDir-M": 0.2, "HumanoidDir": 0.2,
              "HalfCheetahVel": 0.05, "UmazeGoal-M": 0.02}


@pytest.mark.parametrize("name", sorted(DISTRIBUTIONS))
def test_paper_preset_equals_spec(name):
    cfg = load_preset("paper", name)
    assert cfg.env.contact_forces == "zero"  # SPEC.md "Fidelity": cfrc_ext as mujoco-py 2.0 had it
    c = cfg.collect
    assert (c.interactions, c.sac_steps) == (INTERACTIONS[name], SAC_STEPS[name])
    assert c.random_steps == 10_000 and c.updates_per_step == 1 and c.horizon is None
    s = c.sac
    assert s.policy_hidden == (256, 256) and s.q_hidden == (1024,) * 7
    assert (s.lr, s.tau, s.batch_size, s.gamma) == (3e-4, 5e-3, 256, 0.99)
    b = cfg.teachers.bcq
    assert b.actor_hidden == b.critic_hidden == (400, 300) and b.vae_hidden == (750, 750)
    assert (b.lr, b.batch_size, b.gamma, b.tau, b.phi, b.lmbda, b.n_candidates) == (
        3e-4, 100, 0.99, 0.005, 0.05, 0.75, 10)
    assert b.steps == BCQ_STEPS[name] and b.select_best_by_online_return is False
    r, n = cfg.teachers.reward_ensemble, cfg.teachers.next_state_ensemble
    assert (r.members, r.hidden, r.lr, r.batch_size, r.steps) == (20, (128,), 3e-4, 128, 4_000)
    assert (n.members, n.hidden, n.lr, n.batch_size, n.steps) == (20, (256,) * 6, 3e-4, 128, 20_000)
    assert r.init == n.init == cfg.distill.init == "rlkit"  # the official rlkit Mlp initialisation
    d = cfg.distill
    assert (d.latent_dim, d.encoder_hidden) == (20, (200, 200, 200))
    assert (d.q_hidden, d.g_hidden, d.xi_hidden) == ((1024,) * 9, (1024,) * 7, (1024,) * 8)
    assert (d.lr, d.batch_size, d.context_size, d.beta, d.margin, d.n_candidates) == (
        3e-4, 128, 64, 0.1, 2.0, 10)
    assert d.reward_threshold == THRESHOLDS[name]
    assert d.next_state_threshold == (0.2 if name == "WalkerParam" else None)
    assert (d.triplet_anchor, d.kl_reduction) == ("accepted", "sum")  # the code, which made the figures
    assert (d.nr_contexts, d.full_context_size, d.precision) == (10, 128, "fp32")
    st = cfg.stage2
    assert (st.epochs, st.steps_per_epoch, st.eval_every) == (1000, 100, 1)
    e = cfg.evaluation
    assert (e.episodes, e.report_from, e.horizon, e.split) == (5, 3, None, "test")
    cb = cfg.contextual_bcq
    assert (cb.critic_hidden, cb.vae_hidden, cb.actor_hidden) == (d.q_hidden, d.g_hidden, d.xi_hidden)
    assert cb.context_size == 128 and cb.vae_trains_encoder is False
    assert cb.batch_size == 128  # SPEC.md "Fidelity": the official in_mdp_batch_size
    p = cfg.pearl
    assert (p.latent_dim, p.hidden, p.reward_scale, p.lr) == (5, (300, 300, 300), 5.0, 3e-4)
    assert (p.gamma, p.tau, p.policy_mean_reg, p.policy_log_std_reg) == (0.99, 0.005, 1e-3, 1e-3)
    assert p.context_size == PEARL_CONTEXT[name]
    assert p.kl_weight == (1.0 if name == "AntGoal" else 0.1)
    t = cfg.transfer
    assert t.imitation_transitions == 10_000 and t.sac.q_hidden == (1024,) * 9
    assert t.warmup_steps == 10_000  # SPEC.md "Fidelity": min_num_steps_before_training
    assert t.eval_every == 1_000  # SPEC.md "Fidelity": the official transfer curves' interval
    assert t.env_steps == TRANSFER_STEPS[name]
    assert (t.sac.tau, t.sac.policy_target_rate, t.sac.separate_critic_batches) == (0.005, 0.1, True)


CONSTANT_KEYS = ("interactions", "sac_steps", "reward_threshold", "next_state_threshold", "kl_weight")


@pytest.mark.parametrize("preset", ["tiny", "quickstart", "paper"])
def test_presets_change_only_scale(preset):
    """Every distribution's constants (Table 2's thresholds, Table 9's interactions, the BCQ lengths)
    have one place, its spec: no preset file holds a per-distribution copy of them or a threshold, and
    every preset has each distribution's thresholds."""
    raw = yaml.safe_load(preset_path(preset).read_text())

    def keys(node, path=""):
        for key, value in (node or {}).items():
            yield f"{path}{key}"
            if isinstance(value, dict):
                yield from keys(value, f"{path}{key}.")

    per_distribution = list(keys(raw.get("distributions")))
    lengths = ["." + ".".join(path) for path in CAPPED]  # the lengths a preset may scale
    assert not [k for k in per_distribution if (k.split(".")[-1] in CONSTANT_KEYS or k.endswith("bcq.steps")
                or k.endswith("pearl.context_size") or k.endswith("transfer.env_steps"))
                and not any(k.endswith(tail) for tail in lengths)]
    # a length a distribution's section sets is a scale: below the distribution's own, not a copy
    for name, section in (raw.get("distributions") or {}).items():
        constants = distribution_constants(name)
        for path in CAPPED:
            node, own = section, constants
            for part in path:
                node = node.get(part) if isinstance(node, dict) else None
                own = own[part]
            key = ".".join(path)
            assert node is None or node < own, f"{preset}: {name}.{key} = {node} copies or exceeds {own}"
    assert not [k for k in keys(raw["defaults"]) if k.endswith("_threshold")]
    for name in DISTRIBUTIONS:
        d = load_preset(preset, name).distill
        assert d.reward_threshold == THRESHOLDS[name]
        assert d.next_state_threshold == (0.2 if name == "WalkerParam" else None)


@pytest.mark.parametrize("preset", ["tiny", "quickstart", "paper"])
def test_presets_never_exceed_a_distributions_lengths(preset):
    """A preset scales the data and the teachers down, never beyond the distribution's own: the
    quickstart's 60K transitions are HalfCheetahVel's and UmazeGoal-M keeps its 30K; an explicit
    override may still go beyond."""
    for name, spec in DISTRIBUTIONS.items():
        cfg = load_preset(preset, name)
        assert cfg.collect.interactions <= spec.interactions
        assert cfg.collect.sac_steps <= spec.sac_steps
        assert cfg.teachers.bcq.steps <= spec.bcq_steps
    if preset == "quickstart":
        assert load_preset(preset, "HalfCheetahVel").collect.interactions == 60_000
        assert load_preset(preset, "UmazeGoal-M").collect.interactions == 30_000
        assert load_preset(preset, "UmazeGoal-M").collect.sac_steps == 30_000  # its data's length
        over = load_preset(preset, "UmazeGoal-M", collect={"interactions": 50_000, "sac_steps": 50_000})
        assert over.collect.interactions == 50_000


@pytest.mark.parametrize("preset", ["tiny", "quickstart", "paper"])
@pytest.mark.parametrize("name", sorted(DISTRIBUTIONS))
def test_every_preset_loads_and_round_trips(preset, name, tmp_path):
    cfg = load_preset(preset, name)
    path = tmp_path / "cfg.yaml"
    path.write_text(dump_yaml(cfg))
    assert load_yaml(path) == cfg


def test_unknown_keys_and_wrong_types_name_the_key(tmp_path):
    with pytest.raises(ConfigError, match="unknown key 'distill.margn'"):
        load_preset("tiny", "HalfCheetahVel").replace({"distill.margn": 1.0})
    with pytest.raises(ConfigError, match="distill.margin must be a number"):
        load_preset("tiny", "HalfCheetahVel").replace({"distill.margin": "wide"})
    with pytest.raises(ConfigError, match="unknown preset 'huge'"):
        load_preset("huge", "HalfCheetahVel")
    bad = tmp_path / "bad.yaml"
    bad.write_text("distribution: HalfCheetahVel\ncollect: {sac_stepz: 3}\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: unknown key 'collect\.sac_stepz'"):
        load_yaml(bad)


def test_exponent_numbers_without_a_dot_are_numbers(tmp_path):
    """PyYAML reads `3e-3` (no dot) as a string; `--set distill.lr=3e-3` and `lr: 3e-4` in a
    YAML file must still mean the number, and a word must still be refused."""
    from mtbrl.cli import parse_override

    cfg = load_preset("tiny", "HalfCheetahVel").replace(dict([parse_override("distill.lr=3e-3")]))
    assert cfg.distill.lr == 3e-3
    path = tmp_path / "cfg.yaml"
    path.write_text(dump_yaml(cfg).replace("lr: 0.003", "lr: 3E-3"))
    assert "3E-3" in path.read_text() and load_yaml(path).distill.lr == 3e-3
    with pytest.raises(ConfigError, match="distill.lr must be a number, got '3e-3x'"):
        cfg.replace({"distill.lr": "3e-3x"})


def test_option_literals_match_their_implementations():
    """The config's choices are the ones make_env and the networks implement (config imports neither)."""
    import typing

    from mtbrl.config import DistillConfig, EnsembleConfig, EnvConfig
    from mtbrl.envs import CONTACT_FORCES
    from mtbrl.nets.mlp import INITS

    assert typing.get_args(typing.get_type_hints(EnvConfig)["contact_forces"]) == CONTACT_FORCES
    for cls in (DistillConfig, EnsembleConfig):
        assert typing.get_args(typing.get_type_hints(cls)["init"]) == INITS
    with pytest.raises(ConfigError, match="env.contact_forces must be one of"):
        load_preset("tiny", "AntDir").replace({"env.contact_forces": "on"})
