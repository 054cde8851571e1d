"""The one set of numba options every kernel compiles with, and the scalar maths they share.

Kernels are plain Python that numba compiles on first call and caches on disk beside the
sources. `NUMBA_DISABLE_JIT=1` (numba's own switch) runs every one of them as plain Python:
step through a stage in a debugger, or measure coverage, that way.

numba checks a cached kernel against its own file only, yet a kernel has the kernels it calls
compiled into it (from other files). So the package's kernels are cached under a stamp of all
of their sources (`KernelCache`): after an edit of any of them, every cached kernel is stale
and compiled again; nothing is deleted.
"""

from __future__ import annotations

import functools
import hashlib
import math
from pathlib import Path

import numba
from numba.core import caching

PACKAGE = Path(__file__).resolve().parents[1]
KERNEL_SOURCES = ("sim", "policies/reference")  # folders of the package whose .py files hold kernels


@functools.lru_cache(maxsize=None)
def sources_stamp(root=PACKAGE, folders=KERNEL_SOURCES):
    """sha256 (hex) of every kernel source under root/folders, in a fixed order."""
    digest = hashlib.sha256()
    for path in sorted(p for f in folders for p in (root / f).glob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


_InTree = getattr(caching, "InTreeCacheLocator", None) or caching._InTreeCacheLocator  # numba < 0.61: private


class KernelCache(_InTree):
    """numba's in-tree cache locator (beside the sources, in __pycache__) for the package's kernel
    files, whose freshness is `sources_stamp()` rather than the file's own."""

    @classmethod
    def from_function(cls, py_func, py_file):
        """This locator for a function of a kernel source of the package, else None."""
        folder = Path(py_file).resolve().parent
        if not any(folder == PACKAGE / f for f in KERNEL_SOURCES):
            return None
        return super().from_function(py_func, py_file)

    def get_source_stamp(self):
        return sources_stamp()


_Impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl
if KernelCache not in _Impl._locator_classes:
    _Impl._locator_classes.insert(0, KernelCache)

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


def inline(fn):
    """fn compiled with numba under `OPTIONS`, its body put into every caller at numba's level
    (inline="always"): for small helpers that take or return groups of arrays, each array of
    which costs a call that passes it (reference counts) some 10 ns otherwise."""
    return numba.njit(inline="always", **OPTIONS)(fn)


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
