"""Input checks the env adapters share: call order, and unit actions (2,) in [-1, 1]."""

from __future__ import annotations

import numpy as np

# "clip": an entry outside [-1, 1] saturates, as an actuator does; "error": it raises.
ACTION_BOUNDS = ("clip", "error")
ROUNDING = 1e-6  # float rounding beyond +-1 that "error" mode still accepts (and clips)


def action_bounds_mode(value):
    """The `action_bounds` option, validated: "clip" or "error"."""
    if value not in ACTION_BOUNDS:
        raise ValueError(f"action_bounds must be one of {ACTION_BOUNDS}, got {value!r}")
    return value


def unit_action(label, action, mode):
    """`action` as a float (2,) array in [-1, 1]: outside it clipped ("clip") or refused
    ("error"). A non-real dtype, a shape other than (2,), NaN or inf raise ValueError in both
    modes; `label` names the action in the message ("action for robot_1", "actions[0, 1]")."""
    arr = np.asarray(action)
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{label} must be a real number array, got dtype {arr.dtype} ({action!r})")
    if arr.shape != (2,):
        raise ValueError(f"{label} must have shape (2,), got {arr.shape} ({action!r})")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{label} contains NaN or inf: {action!r}")
    if mode == "error" and np.any(np.abs(arr) > 1.0 + ROUNDING):
        raise ValueError(f"{label} must lie in [-1, 1] (scaled to v, omega limits; "
                         f"action_bounds='clip' saturates instead), got {action!r}")
    return np.clip(arr.astype(float), -1.0, 1.0)


def require_reset(sim, what):
    """RuntimeError unless `sim` holds a world (reset has run): `what`, e.g. "state()", needs one."""
    if sim.world is None:
        raise RuntimeError(f"{what} called before reset(): call reset(seed=...) first")
