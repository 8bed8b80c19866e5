"""alice-il: imitation learning under feedback-driven covariate shift (BC, DAgger, the ALICE family)."""

from alice_il.blas import pin_blas_kernel

pin_blas_kernel()  # before anything imports NumPy: one BLAS kernel on every x86-64 machine (alice_il/blas.py)

__version__ = "0.1.0"
