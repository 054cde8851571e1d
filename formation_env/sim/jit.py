"""The one set of numba options every kernel compiles with, and the scalar maths they share.

Kernels are plain Python that numba compiles on first call and caches on disk beside the
sources. `NUMBA_DISABLE_JIT=1` (numba's own switch) runs every one of them as plain Python:
step through a stage in a debugger, or measure coverage, that way.
"""

from __future__ import annotations

import math

import numba

# cache: compiled once per machine; nogil: other Python threads run during a step; numpy's
# error model: a division by zero gives inf or nan, as numpy does, instead of raising.
OPTIONS = {"cache": True, "nogil": True, "error_model": "numpy"}


def plain(group):
    """A NamedTuple of arrays and numbers (nested ones too) as plain tuples. Kernels called from
    Python take their argument groups so and name them again on entry (`WorldState(*w)`):
    numba's dispatcher types a plain tuple of arrays on its fast path, a NamedTuple through
    Python, which costs more than a small step's work."""
    return tuple(plain(x) if isinstance(x, tuple) else x for x in group)


def jit(fn):
    """fn compiled with numba under `OPTIONS`."""
    return numba.njit(**OPTIONS)(fn)


@jit
def wrap(a):
    """Angle a (rad) wrapped to (-pi, pi]."""
    b, period = math.pi - a, 2.0 * math.pi
    if 0.0 < b < period:  # the common case, exact: no fmod
        return math.pi - b
    return math.pi - b % period


@jit
def arc(x, y, theta, v, omega, dt):
    """The pose (x m, y m, theta rad) after the exact unicycle arc of (v m/s, omega rad/s)
    over dt s. The chord is v dt sin(h) / h along theta + h, h = omega dt / 2 (1 at h = 0)."""
    half = 0.5 * omega * dt
    chord = v * dt * (math.sin(half) / half if half != 0.0 else 1.0)
    return x + chord * math.cos(theta + half), y + chord * math.sin(theta + half), wrap(theta + 2.0 * half)
