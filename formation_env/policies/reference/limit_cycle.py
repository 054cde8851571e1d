"""Obstacle avoidance by limit cycles (paper Sec. III-B, eqs. 17-19 and Algorithm 2), for one robot.

Compiled scalar functions (numba, `formation_env.sim.jit`), callable from Python as they are.
Lengths in m, angles in rad, speeds in m/s; vectors are (x, y) tuples. Positions are relative to
the obstacle centre, rel = p_robot - O, in any proper rotation of the world frame (the field is
rotation equivariant: its angle shifts by the rotation, its turn rate is unchanged). Direction
s = +1.0 clockwise (CW), -1.0 counter-clockwise (CCW). Tags: [P] the paper's equation or rule, [X] ours.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from ...sim.jit import jit
from .vectors import length

# Gains.compensation: how the velocity of the avoided body enters the desired velocity (see
# `compensation`); ReferenceParams.robot_compensation names the last three.
OFF, APPROACH, FULL, NONE = 0, 1, 2, 3


class Cycle(NamedTuple):
    """One limit cycle."""

    s: float  # +1.0 CW, -1.0 CCW
    r_c: float  # m, its radius
    mu: float  # 1, the radial gain
    normalized: bool  # lengths in units of R_c (else in metres, the paper-verbatim form)


@jit
def influence_radius(r_obstacle, r_robot, delta):
    """Radius R_I = R_O + R_R + Delta (m) of the obstacle's circle of influence [P Sec. III-B]."""
    return r_obstacle + r_robot + delta


@jit
def obstacle_frame(rel, target_rel):
    """Robot coordinates (x_o, y_o) (m) in the obstacle frame of Algorithm 2 [P]; rel = p_robot - O,
    target_rel = p_T - O. X_O points from the obstacle centre toward the target (our reading [X]:
    the paper only says the axis passes through both), Y_O is X_O turned by +90 deg. A target on
    the centre leaves X_O undefined; +x is used [X]."""
    tx, ty = target_rel
    norm = length(target_rel)
    ex, ey = (tx / norm, ty / norm) if norm > 0.0 else (1.0, 0.0)
    x, y = rel
    return x * ex + y * ey, -x * ey + y * ex


@jit
def avoidance_direction(y_o):
    """Direction s of Algorithm 2 [P]: CW (+1) if y_o > 0, CCW (-1) otherwise; y_o = 0 picks CW [X].
    With X_O toward the target this is the short way round: a robot above the X_O axis passes over the top."""
    return 1 if y_o >= 0.0 else -1


@jit
def cycle_radius(r_influence, x_o, xi):
    """Limit-cycle radius R_c (m) and phase of Algorithm 2 [P]: (r_c, repulsive bool). x_o < 0
    (robot on the far side of the obstacle from the target): attractive phase, R_c = R_I - xi;
    otherwise repulsive phase, R_c = R_I + xi, so that the robot leaves the circle of influence
    smoothly instead of riding on R_I (which would make the controllers chatter)."""
    repulsive = x_o >= 0.0
    return (r_influence + xi if repulsive else r_influence - xi), repulsive


@jit
def _field_units(rel, cycle):
    """(x, y) in the field's length unit, its constant c and the unit (m): R_c and c = 1
    (normalized), or 1 m and c = R_c (paper-verbatim)."""
    unit = cycle.r_c if cycle.normalized else 1.0
    c = 1.0 if cycle.normalized else cycle.r_c
    return rel[0] / unit, rel[1] / unit, c, unit


@jit
def cycle_field(rel, cycle):
    """Limit-cycle vector field f = (f_x, f_y), eqs. (17) CW / (18) CCW [P]:
    f = (s y + mu x g, -s x + mu y g), g = c^2 - x^2 - y^2, with lengths in units of R_c and c = 1
    (normalized, scale-free [X]) or in metres and c = R_c (paper-verbatim, mu = 1 gives eqs.
    17/18 exactly). In metres g carries m^2, so the same equations behave differently in m and
    cm; the normalized form has r = R_c as a stable orbit with a unit-free approach rate. f is
    unitless (normalized) or in m (verbatim); only its direction is the set-point, eq. (19)."""
    x, y, c, _ = _field_units(rel, cycle)
    g = c * c - x * x - y * y
    return cycle.s * y + cycle.mu * x * g, -cycle.s * x + cycle.mu * y * g


@jit
def cycle_jacobian(rel, cycle):
    """Jacobian d f / d rel ((J00, J01), (J10, J11)) of `cycle_field` per metre of rel [X].

    In field units J = [[mu (g - 2x^2), s - 2 mu x y], [-s - 2 mu x y, mu (g - 2 y^2)]]; dividing
    by the length unit converts to d f / d(m)."""
    x, y, c, unit = _field_units(rel, cycle)
    g, s, mu = c * c - x * x - y * y, cycle.s, cycle.mu
    return ((mu * (g - 2.0 * x * x) / unit, (s - 2.0 * mu * x * y) / unit),
            ((-s - 2.0 * mu * x * y) / unit, mu * (g - 2.0 * y * y) / unit))


@jit
def _unit_field(f):
    """f / |f| and |f|; (0, 0) where |f| < 1e-12 (the field vanishes at the obstacle centre)."""
    norm = length(f)
    if norm < 1e-12:
        return (0.0, 0.0), norm
    return (f[0] / norm, f[1] / norm), norm


@jit
def cycle_setpoint(rel, cycle, v_robot, v_obstacle):
    """Avoidance set-point heading theta_S (rad), eq. (19) with atan2 [P], and the speed |u| (m/s).

    v_robot (m/s) the speed of eq. (20a); v_obstacle (m/s) the velocity added to the field's
    (`compensation`). The desired velocity u = v_robot f/|f| + v_obstacle makes the motion
    *relative to the obstacle* follow the limit cycle [X] (without it two robots avoiding each
    other orbit one another and drift off together); for a static obstacle theta_S is exactly
    eq. (19). u = 0 has no direction: the bare field's is used (theta_S = 0 where f vanishes too)."""
    (hx, hy), _ = _unit_field(cycle_field(rel, cycle))
    ux, uy = v_robot * hx + v_obstacle[0], v_robot * hy + v_obstacle[1]
    speed2 = ux * ux + uy * uy
    if speed2 < 1e-18:
        ux, uy = hx, hy
    return math.atan2(uy, ux), math.sqrt(speed2)


@jit
def cycle_setpoint_rate(rel, rel_velocity, cycle, v_robot, v_obstacle):
    """omega_S (rad/s): the analytic rate of `cycle_setpoint` along rel_velocity (m/s) = robot
    velocity - obstacle velocity [X]: d atan2(u) / dt = (u x u_dot) / |u|^2 with u_dot = v_robot
    d(f/|f|)/dt, f_dot = J rel_velocity (`cycle_jacobian`), speeds held constant over the period
    (paper_spec section 8; (f x f_dot) / |f|^2 for static obstacles). 0 where the field vanishes."""
    (hx, hy), norm = _unit_field(cycle_field(rel, cycle))
    if norm < 1e-12:
        return 0.0
    (j00, j01), (j10, j11) = cycle_jacobian(rel, cycle)
    fdx, fdy = j00 * rel_velocity[0] + j01 * rel_velocity[1], j10 * rel_velocity[0] + j11 * rel_velocity[1]
    along = hx * fdx + hy * fdy
    hdx, hdy = (fdx - hx * along) / norm, (fdy - hy * along) / norm  # d(f/|f|)/dt
    ux, uy = v_robot * hx + v_obstacle[0], v_robot * hy + v_obstacle[1]
    udx, udy = v_robot * hdx, v_robot * hdy
    u2 = ux * ux + uy * uy
    if u2 < 1e-18:  # u = 0 has no direction: the bare field's rate, as in cycle_setpoint
        ux, uy, udx, udy = hx, hy, hdx, hdy
        u2 = max(ux * ux + uy * uy, 1e-300)
    return (ux * udy - uy * udx) / u2


@jit
def compensation(rel, body_vel, is_robot, mode):
    """Velocity (m/s) added to the field's desired velocity for the avoided body [X]; rel = p_robot - O
    (m), body_vel (m/s); mode OFF (adds nothing), APPROACH, FULL or NONE. An obstacle that does not
    react gets full compensation. A robot reacts to us in turn, and copying its whole velocity makes
    two robots copy each other until both saturate side by side and fly off together; so APPROACH
    compensates only its approach component along the line of centres, which pushes us away and is
    never an approach seen from the other robot; NONE adds nothing for robots."""
    if mode == OFF or (is_robot and mode == NONE):
        return 0.0, 0.0
    if mode == FULL or not is_robot:
        return body_vel
    dist = length(rel)
    hx, hy = (rel[0] / dist, rel[1] / dist) if dist > 0.0 else rel
    approach = max(body_vel[0] * hx + body_vel[1] * hy, 0.0)
    return approach * hx, approach * hy
