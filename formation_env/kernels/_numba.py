"""numba if installed, the one set of compile options every kernel uses, and threaded kernels."""

from __future__ import annotations

import hashlib
import os
import pathlib
import threading
import types

import numpy as np

try:
    import numba
except ImportError:  # the numpy paths are complete on their own
    numba = None

available = numba is not None
prange = numba.prange if available else range
_HERE = pathlib.Path(__file__).parent


def drop_stale_cache(folder=_HERE):
    """Delete the kernels cached on disk in folder/__pycache__ unless they were compiled from
    the package's current sources. numba checks only the file of the kernel it loads, not the
    files of the kernels that one calls (after_events, in simulation.py, calls the observation
    kernel of observations.py), so an edited kernel could otherwise keep running, stale, inside
    another. Returns whether it deleted them; without a writable __pycache__, does nothing."""
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sorted(folder.glob("*.py")))).hexdigest()
    cache, stamp = folder / "__pycache__", folder / "__pycache__" / "kernel_sources.sha256"
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass  # no stamp yet
    try:
        cache.mkdir(exist_ok=True)
        for f in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
            f.unlink(missing_ok=True)
        partial = stamp.with_suffix(f".{os.getpid()}")
        partial.write_text(digest)
        partial.replace(stamp)  # atomic: a process starting beside this one reads all of it or none
    except OSError:  # a read-only install: its sources do not change either
        return False
    return True


if available:
    drop_stale_cache()

# Robots in a batch from which a threaded kernel shares its worlds out among numba's threads:
# below it, handing work to the threads costs more than they save (benchmarks/README.md).
THREADED_FROM = 256
# Threading layers whose hand-over is cheap and which other threads may enter too. numba's
# workqueue takes ~0.1 ms per parallel call on small VMs, slower than one thread.
_GOOD_LAYERS = ("omp", "tbb")
_OPTIONS = {"cache": True, "nogil": True, "error_model": "numpy"}


def jit(fn):
    """fn compiled with numba (cached on disk; division by zero as in numpy), or fn as it is
    without numba."""
    return numba.njit(**_OPTIONS)(fn) if available else fn


if available:
    @numba.njit(parallel=True, cache=True)
    def _probe(out):
        for i in prange(len(out)):
            out[i] = i


# Threads are opt-in: FORMATION_ENV_THREADED=1 or `kernels.set_threaded(True)`. Once GNU OpenMP
# has run in a process, torch runs 1.5-3x slower in it (measured, cause not pinned down), and
# training mixes the two (benchmarks/README.md).
_threads = {"on": os.environ.get("FORMATION_ENV_THREADED", "0") == "1", "pid": None, "layer": None}


def set_threaded(on):
    """Let the world kernels share large batches out among numba's threads (True), or not."""
    _threads["on"] = bool(on)


def threads_usable():
    """Whether the threaded builds may run here: threads are switched on (`set_threaded`),
    numba has > 1 thread (NUMBA_NUM_THREADS, numba.set_num_threads), its threading layer is
    OpenMP or TBB (found by one small parallel call, made from the main thread), and this is the
    process that made it. A forked child of that process stays on one thread: GNU OpenMP kills
    a forked child that enters it (the evaluation's worker pool forks)."""
    if not (available and _threads["on"]) or numba.get_num_threads() < 2:  # the call starts numba's threads
        return False
    if _threads["pid"] is None:
        if threading.current_thread() is not threading.main_thread():
            return False
        _probe(np.empty(2))
        _threads["pid"], _threads["layer"] = os.getpid(), numba.threading_layer()
    return _threads["pid"] == os.getpid() and _threads["layer"] in _GOOD_LAYERS


class _Threaded:
    """A kernel fn(*args, first, stop) that computes worlds first..stop-1 of a batch, callable as
    kernel(*args, batch=(B, N)) for B worlds of N robots (or nodes): on the calling thread, or
    in shares of the worlds looped over with `prange` on numba's threads. Each world is
    computed by the same code either way, so both give the same bits."""

    def __init__(self, fn):
        self.serial = numba.njit(**_OPTIONS)(fn)
        self.parallel = numba.njit(parallel=True, **_OPTIONS)(_shares(self.serial, fn))
        self.__doc__, self.__name__ = fn.__doc__, fn.__name__

    def __call__(self, *args, batch):
        """Run on batch = (B, N): threaded from THREADED_FROM robots (B * N) when
        `threads_usable()`."""
        if batch[0] * batch[1] >= THREADED_FROM and threads_usable():
            return self.parallel(numba.get_num_threads(), batch[0], *args)
        return self.serial(*args, 0, batch[0])


def _shares_of(parts, nb, *args):
    """The loop that hands `_kernel` its share of the worlds, one part per thread (a template:
    `_shares` gives each kernel its own copy)."""
    for part in prange(parts):
        _kernel(*args, part * nb // parts, (part + 1) * nb // parts)  # noqa: F821 - a global of each copy


def _shares(kernel, fn):
    """`_shares_of` for `kernel` (fn compiled), with `kernel` a global rather than a closure
    variable: numba's disk cache cannot key a closure over a dispatcher, and would compile it
    again in every process."""
    # numba's disk cache names a function by file and qualified name and checks that file's
    # stamp: take fn's, so editing fn's module recompiles this loop around it too.
    code = _shares_of.__code__.replace(co_filename=fn.__code__.co_filename, co_firstlineno=fn.__code__.co_firstlineno)
    shares = types.FunctionType(code, {"_kernel": kernel, "prange": prange}, fn.__name__ + "_shares")
    shares.__qualname__ = fn.__qualname__ + "_shares"
    shares.__module__ = fn.__module__
    return shares


def threaded(fn):
    """fn(*args, first, stop) as a `_Threaded` kernel; without numba, fn over all worlds. Either
    way its `serial` is fn(*args, first, stop) itself (compiled), for other kernels to call."""
    if available:
        return _Threaded(fn)
    run = lambda *args, batch: fn(*args, 0, batch[0])  # noqa: E731
    run.serial = fn
    return run
