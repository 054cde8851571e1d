"""numba if installed, and the one set of compile options every kernel uses."""

from __future__ import annotations

try:
    import numba
except ImportError:  # the numpy paths are complete on their own
    numba = None

available = numba is not None


def jit(fn):
    """fn compiled with numba (cached on disk; division by zero as in numpy), or fn as it is
    without numba."""
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn) if available else fn
