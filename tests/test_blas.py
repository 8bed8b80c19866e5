"""One BLAS kernel on every x86-64 machine (alice_il/blas.py): MuJoCo rows do not depend on
whether the CPU has AVX-512."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from alice_il import blas

needs_x86 = pytest.mark.skipif(not blas.applies(), reason="the pin applies to Linux x86-64 CPUs with AVX2 and FMA")


def _python(code: str, **env: str) -> str:
    e = {k: v for k, v in os.environ.items() if k != blas.ENV} | env
    out = subprocess.run([sys.executable, "-W", "always", "-c", code], env=e, capture_output=True, text=True,
                         check=True, timeout=120)
    return out.stdout.strip() + "|" + out.stderr.strip()


@needs_x86
def test_importing_alice_il_first_pins_the_avx2_kernel():
    out = _python("import os, alice_il, numpy; from alice_il.blas import blas_core; "
                  "print(os.environ['OPENBLAS_CORETYPE'], blas_core())")
    assert out.startswith("Haswell Haswell|"), out


@needs_x86
def test_a_kernel_the_user_chose_wins():
    out = _python("import os, alice_il; from alice_il.blas import blas_core; print(os.environ['OPENBLAS_CORETYPE'])",
                  OPENBLAS_CORETYPE="Zen")
    assert out.startswith("Zen|"), out


@needs_x86
def test_numpy_imported_first_is_recorded_and_warned_about_when_the_kernel_differs():
    out = _python("import numpy, alice_il; from alice_il.experiments.provenance import platform_info; "
                  "print(platform_info()['blas_core'])")
    core = out.split("|")[0]
    assert core  # recorded in every row's platform
    if core != "Haswell":  # an AVX-512 machine: the pin came too late, and the user is told
        assert "import alice_il before numpy" in out, out


@needs_x86
def test_the_shipped_walker2d_expert_reproduces_its_card_exactly():
    # the card was measured on an AVX2-only machine; with the pinned kernel its first evaluation
    # episodes give the same returns to the last printed digit on any x86-64 CPU (with the AVX-512
    # kernel the first one is 4,414.583 instead of 4,411.547)
    pytest.importorskip("mujoco")
    from alice_il.experts.core import evaluate
    from alice_il.experts.load import load_expert

    assert blas.blas_core() == "Haswell"  # conftest imports alice_il before NumPy
    card = json.loads((Path(blas.__file__).parent / "experts/zoo/Walker2d-v5/card.json").read_text())
    returns, _ = evaluate(load_expert(None, "Walker2d-v5"), 2, seed=card["eval"]["seed"])
    np.testing.assert_array_equal(np.round(returns, 3), card["eval"]["returns"][:2])
