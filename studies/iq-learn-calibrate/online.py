"""Online IQ-Learn's objective on a classic Easy preset: the installed objective or one of the
variants the study compared, patched in for this process only.

    python studies/iq-learn-calibrate/online.py VARIANT PARAMS_JSON [SEED ...]   (default seeds 0 1 2)
    PRESET=acrobot/easy python studies/iq-learn-calibrate/online.py installed '{"online_steps": 10000}'

VARIANT:
  installed      the library's objective (the χ² term on the expert's rows); ``target`` as given in PARAMS
  chi-all        the χ² term on every row, the agent's at its stored action (the objective before the study)
  chi-policy     the χ² term on every row, the agent's at an action sampled from softmax(Q/α) (the
                 authors' ``regularize``); discrete actions only
  value-expert   the value term on the expert's rows only (the agent's rows then enter no critic loss)
  no-terminal    the installed objective with every ``done`` set to 0 (nothing terminates)
One JSON line per seed: the return over 10 evaluation episodes, the mismatch, the training episodes'
mean return. No store: the rows are printed, not saved.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import json  # noqa: E402
import sys  # noqa: E402

import torch  # noqa: E402

from alice_il.algorithms import iq_learn, iq_learn_nets  # noqa: E402
from alice_il.experiments.config import RunConfig, from_dict  # noqa: E402
from alice_il.experiments.presets import apply_preset  # noqa: E402
from alice_il.experiments.runner import run_cell  # noqa: E402
from alice_il.utils import set_torch_threads  # noqa: E402


def _loss(value_rows: str, chi_rows: str):  # type: ignore[no-untyped-def]
    def loss(q, v, next_v, done, is_expert, gamma, chi_alpha):  # type: ignore[no-untyped-def]
        y = (1 - done) * gamma * next_v
        r = q - y
        value = (v - y)[is_expert].mean() if value_rows == "expert" else (v - y).mean()
        chi2 = ((r[is_expert] if chi_rows == "expert" else r) ** 2).mean() / (4 * chi_alpha)
        total = -r[is_expert].mean() + value + chi2
        return total, {"losses/iq": float(total.detach()), "charts/expert_reward": float(r[is_expert].mean().detach())}
    return loss


def _chi_policy_q_value(self, net, x, a):  # type: ignore[no-untyped-def]
    """Agent.q_value at the stored action on the expert's rows (the minibatch's first half online) and
    at an action sampled from softmax(Q/α) on the agent's (discrete); the agent's Q enters only the
    χ² term, so with ``chi-all``'s loss this is the authors' ``regularize``."""
    q_all = net(x)
    sampled = torch.multinomial(torch.softmax(q_all.detach() / self.cfg.temperature, -1), 1, generator=self.gen)
    expert = (torch.arange(len(x)) < len(x) // 2).view(-1, 1)
    return q_all.gather(1, torch.where(expert, a.long().view(-1, 1), sampled))[:, 0]


def patch(variant: str) -> None:
    if variant == "chi-all":
        iq_learn_nets.iq_loss = _loss("all", "all")
    elif variant == "value-expert":
        iq_learn_nets.iq_loss = _loss("expert", "expert")
    elif variant == "chi-policy":
        iq_learn_nets.iq_loss = _loss("all", "all")
        iq_learn_nets.Agent.q_value = _chi_policy_q_value
    elif variant == "no-terminal":
        minibatch = iq_learn._minibatch

        def no_done(*a, **k):  # type: ignore[no-untyped-def]
            b = minibatch(*a, **k)
            b["done"] = torch.zeros_like(b["done"])
            return b
        iq_learn._minibatch = no_done
    elif variant != "installed":
        raise SystemExit(f"unknown variant {variant!r}: installed, chi-all, chi-policy, value-expert, no-terminal")


def main() -> None:
    variant, params = sys.argv[1], json.loads(sys.argv[2])
    if variant == "chi-policy" and not params.get("online_steps"):
        raise SystemExit("chi-policy needs online_steps > 0 (the agent's rows are the minibatch's second half)")
    seeds = [int(s) for s in sys.argv[3:]] or [0, 1, 2]
    patch(variant)
    set_torch_threads()
    preset = os.environ.get("PRESET", "cartpole/easy")
    cfg = from_dict(RunConfig, apply_preset({"preset": preset, "algo": "iq-learn", "eval_episodes": 10,
                                             "params": params}))
    for row in run_cell(cfg, seeds, progress=False):
        print(json.dumps({"preset": preset, "variant": variant, "params": params, "seed": row["seed"],
                          "return": row["return_mean"], "mismatch": round(row["mismatch"], 3),
                          "train_return": row["iq_train_env_return"], "wall_s": round(row["wall_s"], 1)}), flush=True)


if __name__ == "__main__":
    main()
