import numpy as np
import pytest

from alice_il.envs import make, set_state
from alice_il.envs import yellow_light as yl

ENV = "alice_il/YellowLight-v0"
SPEC = "alice_il.envs.yellow_light:expert"


def test_stop_distance_and_slack_invariance_under_braking():
    assert yl.stop_distance(np.array([14.0]))[0] == pytest.approx(14.0**2 / (2 * 4.0))
    assert yl.stop_distance(np.array([0.0]))[0] == 0.0
    rng = np.random.default_rng(0)
    v = rng.uniform(0, 14, 200)
    d = rng.uniform(0, 80, 200)
    v2 = np.maximum(v - 4.0 * 0.5, 0)
    d2 = d - 0.5 * (v + v2) * 0.5
    # braking keeps slack = d − stop distance constant, so the expert's commitment is consistent
    np.testing.assert_allclose(d2 - yl.stop_distance(v2), d - yl.stop_distance(v), atol=1e-12)


def test_expert_decisions_hand_checked():
    G, Y, R = yl.GREEN, yl.YELLOW, yl.RED
    T, B = yl.THROTTLE, yl.BRAKE
    cases = [  # d, v, phase, since, crosswalk, prev -> action
        (-3.0, 10.0, R, 2, 1, T, T),  # past the line: clear the intersection
        (50.0, 14.0, G, 3, 0, T, T),  # green: drive
        (5.0, 0.0, G, 0, 1, B, B),  # green but pedestrians in the crosswalk: keep waiting
        (5.0, 0.0, G, 2, 0, B, T),  # crosswalk clear: release
        (60.0, 14.0, Y, 0, 0, T, B),  # yellow, slack 35.5 m >= 4 m: stop
        (20.0, 14.0, Y, 0, 0, T, T),  # yellow, cannot stop (slack < 0), can clear: go
        (26.0, 14.0, Y, 0, 0, T, T),  # slack 1.5 m < 4 m but can clear: go
        (26.0, 14.0, Y, 0, 0, B, B),  # hysteresis: already braking and a stop is possible
        (26.0, 14.0, Y, 5, 0, T, B),  # cannot clear in the 1 step left, can still stop: brake
        (10.0, 2.0, R, 3, 1, B, B),  # holding at red
    ]
    obs = np.zeros((len(cases), yl.OBS_DIM), dtype=np.float32)
    for i, (d, v, ph, since, cw, prev, _) in enumerate(cases):
        obs[i, yl.D], obs[i, yl.V] = d / 100, v / 14
        obs[i, yl.G + ph] = 1
        obs[i, yl.SINCE], obs[i, yl.CROSSWALK], obs[i, yl.PEDAL] = since / 10, cw, prev
    np.testing.assert_array_equal(yl.expert(obs), [c[-1] for c in cases])


def test_expert_never_runs_a_red_light_nor_stops_needlessly():
    from alice_il.data import rollout
    from alice_il.experts import load_expert

    ex = load_expert(SPEC, ENV)
    trajs = rollout(ENV, ex, 400, seed=123, record_states=True)
    stops = 0
    for tr in trajs:
        assert np.all(tr.rews >= 0)  # every penalty makes a step's reward negative
        s = tr.states
        for t in range(len(tr)):
            phase, _ = yl.light_at(t, int(s[t, 4]))
            if s[t, 0] > 0 >= s[t + 1, 0]:
                assert phase != yl.RED
                assert not yl.crosswalk_at(t, int(s[t, 4]), int(s[t, 5]))
        stops += bool((s[:, 1] < 0.1).any())
    assert 0.5 < stops / len(trajs) < 0.8  # most episodes stop at the light (63%)


def test_penalties_for_red_light_pedestrians_and_needless_stops():
    env = make(ENV)
    env.reset(seed=0)
    # at red (t_yellow = 0: red from step 6), 3 m before the line at 10 m/s, crosswalk empty (lag irrelevant)
    set_state(env, np.array([3.0, 10.0, 6.0, 0.0, 0.0, 0.0]), 6)
    _, r, *_, info = env.step(yl.THROTTLE)
    assert info["ran_red"] and not info["ped_conflict"] and r < -9
    # pedestrians in the crosswalk (red, step 8)
    set_state(env, np.array([3.0, 10.0, 8.0, 0.0, 0.0, 0.0]), 8)
    _, r, *_, info = env.step(yl.THROTTLE)
    assert info["ran_red"] and info["ped_conflict"] and r < -19
    # stopped on green with an empty crosswalk (step 30 > 0 + 6 + 16 + lag 0)
    set_state(env, np.array([20.0, 0.0, 30.0, 1.0, 0.0, 0.0]), 30)
    _, r, *_, info = env.step(yl.BRAKE)
    assert info["needless_stop"] and r == -1.0


def test_restored_state_replays_identically(assert_restore_replays):
    rng = np.random.default_rng(0)
    assert_restore_replays(make(ENV), seed=5, warm=rng.integers(2, size=9), actions=rng.integers(2, size=45),
                           disturb_seed=77, disturb=[1], to_env=int, min_len=11)


def test_demonstrations_have_the_hazard_structure_behind_latching():
    """On expert data, 'braked last step' predicts 'brake' almost always, but the chance of
    releasing *now* given 'still braking on green' is the clearing hazard (< 1/2) at every
    time since green — so a learner that leans on its previous action never releases."""
    from alice_il.data import collect_demos
    from alice_il.experts import load_expert
    from alice_il.types import flatten

    ex = load_expert(SPEC, ENV)
    tx = flatten(collect_demos(ENV, ex, 300, seed=7), history=1)
    prev = tx.prev_acts[:, 0]
    assert np.mean(tx.labels[prev == yl.BRAKE] == yl.BRAKE) > 0.9
    held = (prev == yl.BRAKE) & (tx.obs[:, yl.G] == 1)
    rel = tx.labels[held] == yl.THROTTLE
    since = np.round(tx.obs[held, yl.SINCE] * 10).astype(int)
    for j in range(5):
        assert 0.1 < rel[since == j].mean() < 0.4  # hazard 0.2


@pytest.mark.slow
def test_bc_h_latches_with_low_heldout_error():
    from alice_il.algorithms import bc
    from alice_il.algorithms.api import NoConfig, TrainInputs
    from alice_il.algorithms.bc import BCConfig
    from alice_il.algorithms.fit import FitConfig
    from alice_il.data import collect_demos, rollout
    from alice_il.envs import space_of
    from alice_il.experts import load_expert
    from alice_il.metrics import evaluate, heldout_error
    from alice_il.policies import PolicyConfig

    ex = load_expert(SPEC, ENV)
    space = space_of(make(ENV))
    seeds = [0, 1, 2]
    demos = [collect_demos(ENV, ex, 25, seed=1000 * (s + 1)) for s in seeds]
    held = [collect_demos(ENV, ex, 20, seed=1000 * (s + 1) + 500) for s in seeds]
    out = {}
    for h in (0, 1):
        cfg = BCConfig(policy=PolicyConfig(hidden=(64,), history=h, hide=yl.LEARNER_HIDE), fit=FitConfig(steps=10_000))
        res = bc.train(TrainInputs.from_demos(demos, ENV, bc=cfg, seeds=seeds), NoConfig())
        mm, he, stuck = [], [], []
        for s, p in zip(seeds, res.policies):
            mm.append(evaluate(p, ENV, n_episodes=60, seed=777, space=space, expert=ex).mismatch)
            he.append(heldout_error(p, held[s], space))
            trs = rollout(ENV, p, 60, seed=777, record_states=True)
            stuck.append(np.mean([late_release(tr) for tr in trs if stopped(tr)]))
        out[h] = (np.mean(mm), np.mean(he), np.mean(stuck))
    (bc_mm, bc_he, bc_stuck), (h_mm, h_he, h_stuck) = out[0], out[1]
    assert h_he < bc_he  # BC+H predicts the expert better on held-out demonstrations ...
    assert h_mm > 3 * bc_mm  # ... and far worse on its own states
    assert h_stuck > 0.5 and bc_stuck < 0.1  # once braking, it keeps braking past the green


def stopped(tr) -> bool:
    g2 = int(tr.states[0, 4]) + 6 + 16
    return bool((tr.states[: g2 + 1, 1] < 0.1).any())


def late_release(tr, slack: int = 5) -> bool:
    """Still braking ``slack`` steps after the crosswalk cleared (or never released)."""
    g2 = int(tr.states[0, 4]) + 6 + 16
    clear = g2 + int(tr.states[0, 5])
    a = tr.acts[clear:]
    return bool(len(a) > slack and np.all(a[: slack + 1] == yl.BRAKE))


def _stepwise_stop_distance(v: np.ndarray, p: yl.Params) -> np.ndarray:
    u, dist = v.copy(), np.zeros_like(v)
    for _ in range(int(np.ceil(p.v_max / (p.decel * p.dt))) + 1):
        nxt = np.maximum(u - p.decel * p.dt, 0.0)
        dist += 0.5 * (u + nxt) * p.dt
        u = nxt
    return dist


def _stepwise_steps_to_line(d: np.ndarray, v: np.ndarray, p: yl.Params, max_steps: int = 12) -> np.ndarray:
    dist, u, n = d.copy(), v.copy(), np.full(d.shape, max_steps + 1, dtype=np.int64)
    for k in range(1, max_steps + 1):
        nxt = np.minimum(u + p.accel * p.dt, p.v_max)
        dist = dist - 0.5 * (u + nxt) * p.dt
        u = nxt
        n = np.where((n > max_steps) & (dist <= 0), k, n)
    return n


@pytest.mark.parametrize("p", [yl.DEFAULT, yl.Params(dt=0.3, accel=2.5, decel=3.3, v_max=13.7)])
def test_vectorised_braking_and_throttle_distances_equal_stepping_bit_for_bit(p):
    # the expert's vectorised distances are the floats of stepping one step at a time, speeds
    # above v_max (a float32 observation times v_max) included, so its actions do not change
    rng = np.random.default_rng(1)
    v = np.concatenate([rng.random(4000).astype(np.float32).astype(np.float64) * 14.0,
                        [0.0, p.v_max, p.v_max + 2e-6, 14.2, 1e-9, 2.0, 4.0]])
    d = np.concatenate([rng.uniform(-20, 130, 2000), np.round(rng.uniform(-5, 60, len(v) - 2000) * 4) / 4])
    np.testing.assert_array_equal(yl.stop_distance(v, p), _stepwise_stop_distance(v, p))
    np.testing.assert_array_equal(yl.steps_to_line(d, v, p), _stepwise_steps_to_line(d, v, p))
    assert yl.steps_to_line(np.array(30.0), np.array(7.0), p).shape == ()
