import numpy as np
import pytest

from alice_il.algorithms.bc import BCConfig
from alice_il.algorithms.fit import FitConfig
from alice_il.data import Noise, collect_demos
from alice_il.envs import make, space_of
from alice_il.experiments.diagnose import coverage, diagnose
from alice_il.experiments.presets import PRESETS, apply_preset
from alice_il.experts import load_expert
from alice_il.policies import PolicyConfig


@pytest.mark.parametrize("preset", ["cartpole/easy", "cartpole/hard", "yellow-light/hard"])
def test_diagnostic_classifies_the_presets(preset):
    knobs = apply_preset({"preset": preset})
    env_id = knobs["env"]
    space = space_of(make(env_id))
    expert = load_expert(knobs.get("expert"), env_id)
    demos = collect_demos(env_id, expert, 25, seed=4_000_000, noise=Noise(eps=knobs["noise"]),
                          start_scale=knobs.get("demo_start_scale", 1.0))  # the preset's demonstrator and learner
    cfg = BCConfig(policy=PolicyConfig(hidden=tuple(knobs["hidden"]), hide=tuple(knobs["hide"])),
                   fit=FitConfig(steps=5000, standardize=knobs.get("standardize", "feature")))
    d = diagnose(env_id, demos, space, expert, cfg, seeds=2, episodes=10)
    assert d.regime == PRESETS[preset]["regime"], d.report()
    assert d.ratio_q99_ci[0] <= d.ratio_q99 <= d.ratio_q99_ci[1]


def test_coverage_is_one_on_the_same_distribution_and_low_off_it():
    rng = np.random.default_rng(0)
    demo = rng.normal(size=(2000, 3))
    held = rng.normal(size=(500, 3))
    assert coverage(rng.normal(size=(500, 3)), demo, held) > 0.95
    assert coverage(rng.normal(size=(500, 3)) + 4.0, demo, held) < 0.05


def test_presets_regenerate_identical_demonstrations():
    expert = load_expert(None, "CartPole-v1")
    a = collect_demos("CartPole-v1", expert, 3, seed=11, noise=Noise(eps=0.3), cache=False)
    b = collect_demos("CartPole-v1", expert, 3, seed=11, noise=Noise(eps=0.3), cache=False)
    for x, y in zip(a, b):
        assert np.array_equal(x.obs, y.obs) and np.array_equal(x.acts, y.acts) and np.array_equal(x.states, y.states)
