"""Named difficulty presets: fixed task knobs per regime, so everyone runs the same tasks.

A preset fixes the env, the learner's view and class, the demonstrator and the horizon; the
expert is the shipped one and demonstrations are regenerated bit-for-bit from the seed
(``collect_demos`` hashes everything that produced them). In a suite or ``alice-il run``,
``preset = "acrobot/goldilocks"`` fills in these knobs; keys given explicitly override them.
Each preset records the measurements that placed it in its regime (``calibration``) and, where it
was run, ``alice-il diagnose``'s verdict on it (``diagnose``: 3 BC seeds on one demonstration set).
"""

from __future__ import annotations

from typing import Any

from alice_il.experiments.config import ConfigError

#: Presets withdrawn because they failed their regime's rule, with the reason and the knobs they
#: had (a suite naming one gets this message instead of a silently different task).
RETIRED: dict[str, str] = {
    "cartpole/goldilocks": "retired on 2026-12-17: with the raw-input BC no DAgger beats BC there (seeds 0-19 and "
    "1000-1009, docs/presets.md), so it is not Goldilocks; its knobs were env = 'CartPole-v1', hide = [1], "
    "noise = 0.3, hidden = [64], standardize = 'none' (give them explicitly to run that task)",
    "walker2d/goldilocks": "retired on 2026-12-20, the day it was made: calibrated on seeds 0-4 (BC 2543.2, DAgger "
    "4381.9, +1838.7 [+864.8, +2782.6]) but its confirmation on seeds 1000-1004 failed the rule (BC 3888.8, DAgger "
    "4310.8, +422.0 [-92.2, +996.4], docs/presets.md); its knobs were env = 'Walker2d-v5', hide = [], noise = 0.0, "
    "hidden = [512, 512] (give them explicitly to run that task); Walker2d's Goldilocks preset is now "
    "walker2d/goldilocks-torso",
}

PRESETS: dict[str, dict[str, Any]] = {
    "cartpole/easy": {
        "regime": "easy",
        "diagnose": "EASY, coverage 0.996",
        "knobs": {"env": "CartPole-v1", "hide": [], "noise": 0.0, "hidden": [64], "standardize": "none"},
        "description": "Full observation, noiseless demonstrator: realizable; BC matches the expert.",
        "calibration": "easy-classic (7 seeds, 100k steps): expert 500.0 ± 0.0, BC 500.0 ± 0.0, BC+H 500.0 ± 0.0.",
    },
    "cartpole/hard": {
        "regime": "hard",
        "diagnose": "HARD, coverage 0.000",
        "knobs": {"env": "CartPole-v1", "hide": [], "noise": 0.0, "hidden": [64], "standardize": "none",
                  "demo_start_scale": 0.0},
        "description": "Full observation, noiseless demonstrator, every demonstration started from the mean reset "
        "state (demo_start_scale = 0) while the learner starts from the env's full initial distribution: the "
        "demonstrations cover one path only, so the density ratio is unbounded by construction. (Until 2026-12-17 "
        "this name meant the cart-velocity mask with ε = 0, which the raw-input BC solves: 493.8.)",
        "calibration": "2026-12-17, regimes protocol (25 demos, 10k steps, 50 episodes): seeds 0-19 (hard-candidates) "
        "expert 500, BC 384.9 ± 19.2 (mismatch 0.335), DAgger (default) 500.0 ± 0.0, Δ +115.1 [+107.8, +124.3]; "
        "confirmation seeds 1000-1009 (hard-candidates-confirm) BC 384.5 ± 17.4, DAgger 500.0 ± 0.0, Δ +115.5 "
        "[+104.5, +124.8]. diagnose (3 seeds): HARD, BC 389.5, coverage 0.000, ratio q99 1.4e5.",
    },
    "acrobot/easy": {
        "regime": "easy",
        "diagnose": "EASY, coverage 0.93",
        "knobs": {"env": "Acrobot-v1", "hide": [], "noise": 0.0, "hidden": [64]},
        "description": "Full observation, noiseless demonstrator: realizable; BC matches the expert.",
        "calibration": "5 seeds (25 demos, 10k steps, 20 episodes): expert -90.6, BC -84.5 ± 5.3 (mismatch 0.013); "
        "diagnose (5 seeds): EASY, score 0.99, held-out error 0.005, coverage 0.93, ratio q99 5.0.",
    },
    "acrobot/goldilocks": {
        "regime": "goldilocks",
        "diagnose": "EASY, coverage 0.947 (on its one demonstration set; the benchmark's BC is bimodal over sets, docs/presets.md)",
        "knobs": {"env": "Acrobot-v1", "hide": [4, 5], "history": 1, "noise": 0.0, "hidden": [64]},
        "description": "Both joint velocities hidden from the learner (misspecified), which reads its previous action "
        "(history = 1, so BC here is BC+H): it latches onto the previous torque; the demonstrations still cover the "
        "states it reaches (bounded ratio).",
        "calibration": "5 seeds (25 demos, 10k steps, 20 episodes): expert -90.6, BC(+H) -252 ± 79 (mismatch 0.49), "
        "DAgger(+H) -98 ± 10 (5.3k queries; better on 5 of 5 seeds); diagnose (5 seeds): GOLDILOCKS, held-out error "
        "0.109 vs on-policy mismatch 0.615, coverage 0.99, ratio q99 2.4.",
    },
    "mountaincar/easy": {
        "regime": "easy",
        "diagnose": "EASY, coverage 0.72",
        "knobs": {"env": "MountainCar-v0", "hide": [], "noise": 0.0, "hidden": [64]},
        "description": "Full observation, noiseless demonstrator: realizable; BC matches the expert.",
        "calibration": "5 seeds (25 demos, 10k steps, 20 episodes): expert -105.2, BC -108.7 ± 0.2 (mismatch 0.050); "
        "diagnose (5 seeds): EASY, score 0.97, held-out error 0.015, coverage 0.72, ratio q99 1.06.",
    },
    "mountaincar/goldilocks": {
        "regime": "goldilocks",
        "diagnose": "GOLDILOCKS, coverage 0.817",
        "knobs": {"env": "MountainCar-v0", "hide": [0], "noise": 0.3, "hidden": [64]},
        "description": "Car position hidden from the learner (misspecified: it sees only the velocity), demonstrator "
        "with ε = 0.3 random actions (coverage of the learner's states: bounded ratio).",
        "calibration": "5 seeds (25 demos, 10k steps, 20 episodes): expert -105.2, BC -154.8 ± 10.0 (mismatch 0.49), "
        "DAgger -126.4 ± 2.6 (6.2k queries; better on 5 of 5 seeds, closes 57% of the gap; 10 rounds did not help: "
        "-157 on 3 seeds); diagnose (5 seeds): GOLDILOCKS, held-out error 0.196 vs mismatch 0.486, coverage 0.97, "
        "ratio q99 1.8.",
    },
    "mountaincar/hard": {
        "regime": "hard",
        "diagnose": "HARD, coverage 0.000",
        "knobs": {"env": "MountainCar-v0", "hide": [], "noise": 0.0, "hidden": [64], "demo_start_scale": 0.0},
        "description": "Full observation, noiseless demonstrator, every demonstration started from the mean reset "
        "state (position -0.5, velocity 0) while the learner starts anywhere in [−0.6, −0.4]: one path of "
        "demonstrations, an unbounded density ratio by construction.",
        "calibration": "2026-12-17, regimes protocol: seeds 0-19 (hard-candidates) expert -105.3, BC -128.3 ± 5.8 "
        "(mismatch 0.204), DAgger (default) -104.0 ± 1.7, Δ +24.3 [+21.4, +26.9]; confirmation seeds 1000-1009 BC "
        "-130.6 ± 5.9, DAgger -104.0 ± 1.5, Δ +26.7 [+23.9, +31.4]. diagnose (3 seeds): HARD, BC -127.6, coverage 0.000, ratio q99 9.9.",
    },
    "yellow-light/easy": {
        "regime": "easy",
        "diagnose": "EASY, coverage 0.94",
        "knobs": {"env": "alice_il/YellowLight-v0", "expert": "alice_il.envs.yellow_light:expert", "hide": [], "noise": 0.0,
                  "hidden": [64]},
        "description": "Full observation (speed, crosswalk and pedal visible), noiseless demonstrator: BC matches the "
        "scripted expert.",
        "calibration": "5 seeds (25 demos, 10k steps, 20 episodes): expert 37.3, BC 39.5 ± 4.3 (mismatch 0.0005); "
        "diagnose (5 seeds): EASY, score 0.95 (BC and expert are evaluated on different episodes there), held-out "
        "error 0.000, coverage 0.94, ratio q99 2.8.",
    },
    "yellow-light/goldilocks": {
        "regime": "goldilocks",
        "diagnose": "GOLDILOCKS, coverage 0.998",
        "knobs": {"env": "alice_il/YellowLight-v0", "expert": "alice_il.envs.yellow_light:expert", "hide": [5, 6],
                  "noise": 0.3, "hidden": [64]},
        "description": "The light's timer and the crosswalk hidden from the learner (misspecified: it cannot tell how "
        "long the light has shown its colour nor whether pedestrians are crossing), demonstrator with ε = 0.3 random "
        "actions (coverage: bounded ratio).",
        "calibration": "5 seeds (25 demos, 10k steps, 20 episodes): expert 37.3, BC 15.5 ± 10.6 (mismatch 0.25), "
        "DAgger 37.8 ± 6.1 (3k queries; better on 5 of 5 seeds); diagnose (5 seeds): GOLDILOCKS, held-out error "
        "0.012 vs mismatch 0.329, coverage 0.92, ratio q99 58.",
    },
    "yellow-light/hard": {
        "regime": "hard",
        "diagnose": "HARD, coverage 0.000",
        "knobs": {"env": "alice_il/YellowLight-v0", "expert": "alice_il.envs.yellow_light:expert", "hide": [], "noise": 0.0,
                  "hidden": [64], "demo_start_scale": 0.0},
        "description": "Full observation, noiseless demonstrator, every demonstration started from the mean reset "
        "state (one distance to the light, one yellow duration, one crosswalk delay) while the learner meets the "
        "env's full range of them: the 25 demonstrations are one path, an unbounded density ratio by construction.",
        "calibration": "2026-12-17 screening (seeds 0-9, regimes protocol): BC 27.6 ± 1.0 (mismatch 0.148), DAgger "
        "(library default) 41.2 ± 2.4; diagnose (3 seeds): HARD, BC 28.1 (expert 38.8), coverage 0.000, ratio q99 "
        "1.0e5. 20-seed calibration and the confirmation block: docs/presets.md.",
    },
    "yellow-light/latching": {
        "regime": "goldilocks",
        "knobs": {"env": "alice_il/YellowLight-v0", "expert": "alice_il.envs.yellow_light:expert", "hide": [1, 6, 7], "hidden": [64]},
        "description": "The paper's yellow-light example (docs/yellow-light.md): speed, crosswalk and pedal hidden from "
        "the learner; with history = 1 (BC+H) the learner latches onto its previous brake.",
        "calibration": "latching suite (7 seeds, 20k steps): expert 39.6, BC 41.2 ± 2.6 (mismatch 0.035), BC+H 24.3 ± 18.7 "
        "(mismatch 0.160 with held-out error 0.021), DAgger+H 35.4, ALICE-FAIL+H 40.5.",
    },
    "halfcheetah/easy": {
        "regime": "easy",
        "diagnose": "EASY, coverage 0.991",
        "knobs": {"env": "HalfCheetah-v5", "hide": [], "noise": 0.0, "hidden": [512, 512]},
        "description": "Full observation, noiseless demonstrator, MLP (512, 512) as in the paper: BC matches the "
        "shipped PPO expert.",
        "calibration": "easy-mujoco (7 seeds, 25 demos, 3k steps, lr 1e-3, 50 episodes): expert 5348.5 ± 112.2, "
        "BC 5330.1 ± 258.7, BC+H 5371.7 ± 125.2; diagnose (3 seeds, 3k steps): EASY, score 1.07, held-out error "
        "0.0009, mismatch 0.0006, coverage 0.99, ratio q99 1.55. New BC (2026-12-18, seeds 0-4): 5451.9 ± 185.2.",
    },
    "halfcheetah/goldilocks": {
        "regime": "goldilocks",
        "diagnose": "GOLDILOCKS, coverage 0.961",
        "knobs": {"env": "HalfCheetah-v5", "hide": [8, 9, 10, 11, 12, 13, 14, 15, 16], "noise": 0.0,
                  "hidden": [512, 512]},
        "description": "All velocities (qvel, obs 8-16) hidden from the learner, the standard POMDP construction "
        "(misspecified: the expert sees them); noiseless demonstrator, whose states still cover where BC goes "
        "(bounded ratio).",
        "calibration": "mujoco-algos (5 seeds, 25 demos, 3k steps, lr 1e-3, 50 episodes): expert 5415.5, BC 684.6 "
        "(mismatch 0.335), BC+H 1807.4, DAgger 4341.0 (better on 5 of 5 seeds, 50k queries); diagnose (3 seeds, 3k "
        "steps): GOLDILOCKS, BC score 0.165, held-out error 0.015 vs mismatch 0.048, coverage 0.96, ratio q99 26. "
        "New BC (2026-12-18, seeds 0-4): BC 800.8 ± 500.1, DAgger 4372.6 (+3571.8 [+2676.0, +4040.7], 5/5 seeds).",
    },
    "halfcheetah/hard": {
        "regime": "hard",
        "diagnose": "HARD, coverage 0.00",
        "knobs": {"env": "HalfCheetah-v5", "hide": [8, 9, 10, 11, 12, 13, 14, 15, 16], "noise": 0.0,
                  "hidden": [512, 512], "demo_start_scale": 0.0},
        "description": "halfcheetah/goldilocks' learner (all velocities, obs 8-16, hidden) on demonstrations that all "
        "start from the mean reset state while the learner starts from the env's own initial distribution: one "
        "path of demonstrations and a learner that cannot see the velocities (restricted starts alone leave BC at "
        "the expert on HalfCheetah).",
        "calibration": "2026-12-21, calibration seeds 0-4 (mujoco-preset-candidates; 25 demos, 3k steps, lr 1e-3, 50 "
        "episodes): expert 5431.4, BC -248.4 (-144 / -315 / -219 / -356 / -208), DAgger (library default) 3786.7, Δ "
        "+4035.1 [+3389.7, +4918.1], 5 of 5 seeds, 50k queries; diagnose (3 seeds, 3k steps): HARD, BC -294.1 "
        "(score -0.001), held-out error 0.0019 vs mismatch 0.99, coverage 0.00, ratio q99 266. Confirmed on seeds "
        "1000-1004 (mujoco-presets-confirm, 2026-12-21): expert 5443.3, BC -246.6, DAgger 4377.3, Δ +4623.9 [+4375.5, "
        "+4772.2], 5 of 5 seeds.",
    },
    "hopper/goldilocks": {
        "regime": "goldilocks",
        "diagnose": "GOLDILOCKS, coverage 0.84",
        "knobs": {"env": "Hopper-v5", "hide": [8, 9, 10], "noise": 0.3, "hidden": [512, 512]},
        "description": "The three joint velocities (obs 8-10) hidden from the learner (misspecified: the expert sees "
        "them), demonstrator with Gaussian action noise σ = 0.3 of the half-range (labels stay the expert's intended "
        "actions), whose perturbed states cover where BC goes. hopper/hard is the same mask without the noise.",
        "calibration": "2026-12-20, calibration seeds 0-4 (mujoco-preset-candidates; 25 demos, 3k steps, lr 1e-3, 50 "
        "episodes): expert 3527.3, BC 1025.1 (1337 / 1200 / 846 / 658 / 1084), DAgger (library default) 3112.6 (better on 5 of "
        "5, 46k queries); diagnose (3 seeds, 3k steps): GOLDILOCKS, BC 818 (score 0.23), coverage 0.84, ratio q99 2.1e4. "
        "Confirmed on seeds 1000-1004 (mujoco-presets-confirm): BC 1218.4, DAgger 3384.0, Δ +2165.6 "
        "[+1796.0, +2358.2], 5 of 5 seeds.",
    },
    "hopper/hard": {
        "regime": "hard",
        "diagnose": "HARD, coverage 0.31",
        "knobs": {"env": "Hopper-v5", "hide": [8, 9, 10], "noise": 0.0, "hidden": [512, 512]},
        "description": "The three joint velocities (obs 8-10) hidden from the learner, noiseless demonstrator: BC "
        "collapses into states the demonstrations never visit (diagnose: coverage 0.31) while DAgger recovers the "
        "expert. hopper/goldilocks adds demonstrator noise to the same mask.",
        "calibration": "2026-12-20, calibration seeds 0-4 (mujoco-preset-candidates; 25 demos, 3k steps, lr 1e-3, 50 "
        "episodes): expert 3527.3, BC 888.0 (928 / 873 / 280 / 1897 / 463), DAgger (library default) 3491.4 (better on "
        "5 of 5 seeds, 47k queries); diagnose (3 seeds, 3k steps): HARD, BC 783 (score 0.22), coverage 0.31, ratio q99 "
        "1.1e10. Confirmed on seeds 1000-1004 (mujoco-presets-confirm): BC 845.2, DAgger 3370.8, Δ +2525.6 [+1936.0, "
        "+3128.8], 5 of 5 seeds.",
    },
    "walker2d/goldilocks-torso": {
        "regime": "goldilocks",
        "diagnose": "GOLDILOCKS, coverage 0.996",
        "knobs": {"env": "Walker2d-v5", "hide": [8, 9, 10], "noise": 0.3, "hidden": [512, 512]},
        "description": "The torso's three velocities (qvel[0:3], obs 8-10: forward, vertical, angular) hidden from "
        "the learner (misspecified: the expert sees them; the six joint velocities stay visible), demonstrator with "
        "Gaussian action noise σ = 0.3 of the half-range (labels stay the expert's intended actions), whose perturbed "
        "states cover where BC goes (hopper/goldilocks' construction). It replaces the retired walker2d/goldilocks "
        "(full observation), whose BC was bimodal over demonstration sets.",
        "calibration": "2026-12-21, calibration seeds 0-4 (mujoco-preset-candidates; 25 demos, 3k steps, lr 1e-3, 50 "
        "episodes): expert 4423.8, BC 839.4 (1013 / 832 / 850 / 878 / 624), DAgger (library default) 2282.6, Δ "
        "+1443.3 [+1100.3, +1863.4], 5 of 5 seeds, 34k queries; diagnose (3 seeds, 3k steps): GOLDILOCKS, BC 912 "
        "(score 0.21), coverage 0.996, ratio q99 814. The mask without noise is HARD (coverage 0.29); the full "
        "observation with noise 0.1 or 0.3 lets BC match the expert (seed 0: 4416 / 4489 against 4422). Confirmed on "
        "seeds 1000-1004 (mujoco-presets-confirm, 2026-12-21): expert 4422.5, BC 971.9, DAgger 2327.8, Δ +1355.9 "
        "[+664.2, +1817.7], 5 of 5 seeds.",
    },
    "walker2d/hard": {
        "regime": "hard",
        "diagnose": "HARD, coverage 0.00",
        "knobs": {"env": "Walker2d-v5", "hide": [], "noise": 0.0, "hidden": [512, 512], "demo_start_scale": 0.0},
        "description": "Full observation, noiseless demonstrator, every demonstration started from the mean reset state "
        "while the learner starts from the env's own initial distribution: one path of demonstrations, an unbounded "
        "density ratio by construction (the classic-control Hard presets' construction).",
        "calibration": "2026-12-20, calibration seeds 0-4 (mujoco-preset-candidates): expert 4423.8, BC 736.8 (1054 / 827 / "
        "483 / 890 / 430), DAgger (library default) 4412.2, Δ +3675.4 [+3479.0, +3892.1], 5 of 5 seeds, 48k queries; diagnose (3 "
        "seeds, 3k steps): HARD, BC 351 (score 0.08), coverage 0.00, ratio q99 7.8e7. Confirmed on seeds 1000-1004 "
        "(mujoco-presets-confirm): BC 512.0, DAgger 4414.9, Δ +3902.8 [+3760.4, +4021.1], 5 of 5 seeds.",
    },
    "ant/goldilocks": {
        "regime": "goldilocks",
        "diagnose": "GOLDILOCKS, coverage 0.97",
        "knobs": {"env": "alice_il/AntNoContact-v5", "hide": [19, 20, 21, 22, 23, 24, 25, 26], "noise": 0.3,
                  "hidden": [512, 512]},
        "description": "AntNoContact (Ant-v5 without the contact forces), the eight joint velocities (obs 19-26) hidden "
        "from the learner (misspecified: the expert sees them), demonstrator with Gaussian action noise σ = 0.3 of the "
        "half-range (labels stay the expert's intended actions), whose perturbed states cover where BC goes "
        "(hopper/goldilocks' construction).",
        "calibration": "2026-12-21, calibration seeds 0-4 (mujoco-preset-candidates; 25 demos, 3k steps, lr 1e-3, 50 "
        "episodes): expert 5241.9, BC 2837.8 (2766 / 3110 / 2300 / 2624 / 3390), DAgger (library default) 4169.9, Δ "
        "+1332.0 [+795.3, +1973.4], 5 of 5 seeds, 42k queries; diagnose (3 seeds, 3k steps): GOLDILOCKS, BC 2372 "
        "(score 0.44), coverage 0.97, ratio q99 1.9e3. σ = 0.1 failed (BC 4116.2, DAgger +219.1 [-54.4, +535.3]); "
        "the mask without noise is HARD (coverage 0.61). Confirmed on seeds 1000-1004 (mujoco-presets-confirm, "
        "2026-12-21): expert 5334.2, BC 2446.4, DAgger 3668.2, Δ +1221.8 [+736.8, +1878.9], 5 of 5 seeds.",
    },
    "ant/hard": {
        "regime": "hard",
        "diagnose": "HARD, coverage 0.00",
        "knobs": {"env": "alice_il/AntNoContact-v5", "hide": [], "noise": 0.0, "hidden": [512, 512],
                  "demo_start_scale": 0.0},
        "description": "AntNoContact (Ant-v5 without the contact forces), full observation, noiseless demonstrator, "
        "every demonstration started from the mean reset state while the learner starts from the env's own initial "
        "distribution: one path of demonstrations, an unbounded density ratio by construction (walker2d/hard's "
        "construction).",
        "calibration": "2026-12-20, calibration seeds 0-4 (mujoco-preset-candidates): expert 5241.9, BC 2072.3 (2298 / "
        "2216 / 2636 / 2439 / 773), DAgger (library default) 5372.2, Δ +3300.0 [+2946.7, +4094.8], 5 of 5 seeds, 47k "
        "queries; diagnose (2026-12-21, 3 seeds, 3k steps): HARD, BC 2340 (score 0.43), held-out error 0.0003 vs "
        "mismatch 0.64, coverage 0.00, ratio q99 3.2e4. Confirmed on seeds 1000-1004 (mujoco-presets-confirm, "
        "2026-12-21): BC 2455.8, DAgger 5312.9, Δ +2857.1 [+2073.8, +3640.5], 5 of 5 seeds.",
    },
    "hopper/easy": {
        "regime": "easy",
        "diagnose": "EASY, coverage 0.962",
        "knobs": {"env": "Hopper-v5", "hide": [], "noise": 0.0, "hidden": [512, 512]},
        "description": "Full observation, noiseless demonstrator, MLP (512, 512): BC matches the shipped TD3 expert.",
        "calibration": "easy-mujoco (7 seeds, 25 demos, 3k steps, lr 1e-3, 50 episodes): expert 3528.0 ± 1.3, "
        "BC 3510.6 ± 31.1, BC+H 3391.9 ± 176.9; diagnose (3 seeds, 3k steps): EASY, score 1.003, held-out error "
        "0.25 vs mismatch 0.44 (10%-of-range tolerance; see docs/presets.md), coverage 0.96, ratio q99 4.2.",
    },
}


def preset_names() -> list[str]:
    return sorted(PRESETS)


def apply_preset(d: dict[str, Any]) -> dict[str, Any]:
    """Fill a config dict's unset knobs from its ``preset`` (if any)."""
    name = d.get("preset")
    if not name:
        return d
    if name in RETIRED:
        raise ConfigError(f"preset {name!r} was {RETIRED[name]}")
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; known presets: {', '.join(preset_names())}")
    return {**PRESETS[name]["knobs"], **d}
