"""Dot products and lengths of 2-vectors (..., 2) spelled out in IEEE operations.

numpy's einsum and matmul may fuse multiply-adds or reorder sums depending on the CPU and the
array layout; a * b + c * d written out rounds the same everywhere, and the same as the compiled
kernels (`formation_env.kernels.reference`), so both give the same actions bit for bit.
"""

from __future__ import annotations

import numpy as np


def dot(a, b):
    """a . b (...) of vectors a, b (..., 2) broadcast together."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def norm(a):
    """|a| = sqrt(a_x^2 + a_y^2) (...) of vectors (..., 2); np.hypot where the extra accuracy
    for extreme magnitudes matters."""
    return np.sqrt(dot(a, a))


def matvec(m, v):
    """m v (..., 2) for matrices m (..., 2, 2) and vectors v (..., 2)."""
    return np.stack([m[..., 0, 0] * v[..., 0] + m[..., 0, 1] * v[..., 1],
                     m[..., 1, 0] * v[..., 0] + m[..., 1, 1] * v[..., 1]], -1)
