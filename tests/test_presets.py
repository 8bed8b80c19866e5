"""Every named preset is well-formed: its knobs make a valid RunConfig, its env and expert load,
and the learner view it describes fits the env. Cheap (no training); the calibration itself is
measured, not tested (docs/presets.md)."""

import pytest

from alice_il.envs import make, space_of
from alice_il.experiments.config import ConfigError, RunConfig, from_dict
from alice_il.experiments.presets import PRESETS, apply_preset, preset_names
from alice_il.experiments.runner import cell_keys
from alice_il.experts import load_expert
from alice_il.policies import PolicyConfig

REGIMES = {"easy", "goldilocks", "hard"}


@pytest.mark.parametrize("name", preset_names())
def test_preset_is_well_formed(name):
    p = PRESETS[name]
    assert {"regime", "knobs", "description", "calibration"} <= set(p) <= {"regime", "knobs", "description",
                                                                        "calibration", "diagnose"}, name
    if "diagnose" in p:  # diagnose's verdict, where it was run on the preset
        assert p["diagnose"].split(",")[0] in {"EASY", "GOLDILOCKS", "HARD"}, name
    assert p["regime"] in REGIMES
    assert p["description"] and p["calibration"]
    cfg = from_dict(RunConfig, apply_preset({"preset": name, "algo": "bc"}), where=name)
    assert cfg.preset == name and cfg.env == p["knobs"]["env"]
    env = make(cfg.env)
    space = space_of(env)
    env.close()
    expert = load_expert(cfg.expert, cfg.env)
    assert expert.space.discrete == space.discrete and expert.space.n_actions == space.n_actions
    PolicyConfig(hidden=cfg.hidden, hide=cfg.hide, history=cfg.history).resolved(space)  # hide indices in range
    assert 0.0 <= cfg.noise < 1.0


def test_every_env_has_its_regimes_named_by_the_preset():
    for name, p in PRESETS.items():
        env, _, level = name.partition("/")
        if level in REGIMES:
            assert p["regime"] == level, name


def test_explicit_keys_override_a_preset_and_unknown_presets_are_rejected():
    d = apply_preset({"preset": "mountaincar/goldilocks", "noise": 0.1})
    assert d["noise"] == 0.1 and d["hide"] == [0]
    with pytest.raises(ConfigError, match="unknown preset"):
        apply_preset({"preset": "cartpole/impossible"})


def test_a_retired_preset_says_why_and_gives_its_knobs():
    with pytest.raises(ConfigError, match=r"cartpole/goldilocks.*retired.*hide = \[1\]"):
        apply_preset({"preset": "cartpole/goldilocks"})


def test_a_presets_knobs_are_in_its_rows_key(monkeypatch):
    """presets.py is outside the code digest (its text is documentation); what keeps a row from
    being reused after a preset's knobs change is that the resolved knobs are in the row's key."""
    def key() -> str:
        cfg = from_dict(RunConfig, apply_preset({"preset": "mountaincar/goldilocks", "algo": "bc"}), where="t")
        return cell_keys(cfg, [0])[0]

    before = key()
    monkeypatch.setitem(PRESETS["mountaincar/goldilocks"], "calibration", "re-measured")
    assert key() == before
    knobs = {**PRESETS["mountaincar/goldilocks"]["knobs"], "noise": 0.25}
    monkeypatch.setitem(PRESETS["mountaincar/goldilocks"], "knobs", knobs)
    assert key() != before
