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
mean return. Rows go to ALICE_IL_DATA's store only if one is used by run_cell (none: store=None).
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
    def loss(q, v, next_v, done, is_expert, gamma, chi_alpha, q_reg=None):  # type: ignore[no-untyped-def]
        y = (1 - done) * gamma * next_v
        r = q - y
        value = (v - y)[is_expert].mean() if value_rows == "expert" else (v - y).mean()
        reg = (q if q_reg is None else q_reg) - y
        chi2 = ((reg[is_expert] if chi_rows == "expert" else reg) ** 2).mean() / (4 * chi_alpha)
        total = -r[is_expert].mean() + value + chi2
        return total, {"losses/iq": float(total.detach()), "charts/expert_reward": float(r[is_expert].mean().detach())}
    return loss


def _chi_policy_update(self, b):  # type: ignore[no-untyped-def]
    """Agent.update with the χ² term at Q(s, ã), ã ~ softmax(Q/α), on the agent's rows (discrete)."""
    cfg = self.cfg
    if self.q_target is None:
        next_v = self.value(self.q, b["next_obs"])
    else:
        with torch.no_grad():
            next_v = self.value(self.q_target, b["next_obs"])
    q_all = self.q(b["obs"])
    q = q_all.gather(1, b["act"].long().view(-1, 1))[:, 0]
    sampled = torch.multinomial(torch.softmax(q_all.detach() / cfg.temperature, -1), 1, generator=self.gen)
    q_reg = torch.where(b["is_expert"], q, q_all.gather(1, sampled)[:, 0])
    loss, info = _loss("all", "all")(q, iq_learn_nets.soft_value(q_all, cfg.temperature), next_v, b["done"],
                                     b["is_expert"], cfg.gamma, cfg.chi_alpha, q_reg)
    self.q_opt.zero_grad()
    loss.backward()
    self.q_opt.step()
    if self.q_target is not None:
        with torch.no_grad():
            for p, pt in zip(self.q.parameters(), self.q_target.parameters()):
                pt.mul_(1 - cfg.target_tau).add_(p, alpha=cfg.target_tau)
    return info


def patch(variant: str) -> None:
    if variant == "chi-all":
        iq_learn_nets.iq_loss = _loss("all", "all")
    elif variant == "value-expert":
        iq_learn_nets.iq_loss = _loss("expert", "expert")
    elif variant == "chi-policy":
        iq_learn_nets.Agent.update = _chi_policy_update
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
