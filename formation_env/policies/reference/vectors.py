"""2-vectors as (x, y) tuples: the one helper the controller's modules share."""

from __future__ import annotations

import math

from ...sim.jit import jit


@jit
def length(v):
    """|v| = sqrt(x^2 + y^2) of a vector v = (x, y). Plain sqrt, not hypot: the lengths here are
    far from overflow, and sqrt is one instruction where hypot is a library call."""
    return math.sqrt(v[0] * v[0] + v[1] * v[1])
