"""Optional compiled kernels (numba) for the per-step hot path, with results identical to numpy.

One submodule per numpy module it mirrors: world, observations, structure, assignment, step
(action scaling and reward), reference (the reference controller, policies/reference.py);
simulation runs several of those per world in one call (Simulation.step).

Installed with the `fast` extra (`pip install formation-env[fast]`); without numba, or with the
environment variable ``FORMATION_ENV_NUMBA=0``, every caller runs its numpy code instead.
`enabled` is read at each call, so tests can compare both paths in one process.

Identical means bit for bit, which constrains what a kernel may compute itself. Plain IEEE
operations (+, -, *, /, sqrt, comparisons) round the same in numpy and in numba, which does not
contract a * b + c into a fused multiply-add. numpy's complex multiply and complex abs, exp and
arctan2 run SIMD code that rounds differently from libm (measured on this project's machines),
so kernels take any such value from numpy, and the numpy paths they mirror compute lengths as
sqrt(x * x + y * y) (`world.length`) and spell rotations out in real arithmetic. Kernels call
sin and cos themselves: numpy's float64 versions are libm's, which `_same_trig_as_numpy` checks
at import (the kernels stay off where it fails).
"""

from __future__ import annotations

import os
import warnings

import numpy as np

from . import reference
from ._numba import available, jit, numba, set_threaded
from .assignment import distance_error, priority_assignment
from .observations import observe
from .simulation import after_events, quiet_step
from .step import action_bound, controls, reward
from .structure import advance_targets, node_motion
from .world import step_world

__all__ = ["available", "enabled", "numba", "reference", "action_bound", "advance_targets", "after_events", "controls",
           "distance_error", "node_motion", "observe", "priority_assignment", "quiet_step", "reward", "set_threaded",
           "step_world"]


@jit
def _trig(x, out):
    for i in range(len(x)):
        out[0, i], out[1, i] = np.sin(x[i]), np.cos(x[i])


def _same_trig_as_numpy():
    """Whether numba's sin and cos give numpy's bits here, on 4096 angles up to 1000 rad. Both
    call libm on the machines this project knows; a numpy that ran its own SIMD versions would
    fail this at once (its exp and arctan2 differ from libm on ~10 % of such inputs)."""
    x = np.concatenate([np.random.default_rng(0).uniform(-20.0, 20.0, 4000), np.linspace(-1000.0, 1000.0, 96)])
    out = np.empty((2, len(x)))
    _trig(x, out)
    return out[0].tobytes() == np.sin(x).tobytes() and out[1].tobytes() == np.cos(x).tobytes()


if available and not _same_trig_as_numpy():
    warnings.warn("formation_env.kernels: numba's sin/cos differ from numpy's on this machine; "
                  "the compiled kernels are off (episodes would not match the numpy engine)", stacklevel=2)
    available = False
enabled = available and os.environ.get("FORMATION_ENV_NUMBA", "1") != "0"
