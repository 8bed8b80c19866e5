import os

import alice_il  # noqa: F401  (before NumPy: it pins NumPy's BLAS kernel; alice_il/blas.py)

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np
import pytest
import torch

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _data_dir(tmp_path_factory, monkeypatch):
    # every test session writes generated data into one temporary data folder
    d = tmp_path_factory.getbasetemp() / "alice-il-data"
    monkeypatch.setenv("ALICE_IL_DATA", str(d))
    yield


class PDCartPole:
    """A scripted CartPole controller used as a cheap stand-in expert in unit tests."""

    history = 0
    id = "pd-cartpole"

    def label(self, obs):
        obs = np.asarray(obs)
        return (obs[:, 2] * 10 + obs[:, 3] * 2 + obs[:, 0] * 0.5 + obs[:, 1] * 1.0 > 0).astype(np.int64)

    def act(self, obs, prev, t):
        return self.label(obs)


@pytest.fixture
def pd_expert():
    return PDCartPole()


os.environ.setdefault("MPLBACKEND", "Agg")
