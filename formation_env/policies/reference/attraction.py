"""Attraction to a dynamical target (paper Sec. III-A, eqs. 3-16), for one robot.

Compiled scalar functions (numba, `formation_env.sim.jit`), callable from Python as they are.
Angles in rad, lengths in m, speeds in m/s; vectors are (x, y) tuples, every one in the same frame
(the controller uses the robot frame, where the robot's own heading is 0).
Tags: [P] the paper's equation or rule, [X] ours.
"""

from __future__ import annotations

import math

from ...sim.jit import jit, wrap
from .vectors import length


@jit
def line_of_sight(error):
    """Distance d_S (m), eq. (4) [P], and line-of-sight angle gamma (rad), eq. (7) [P], of error =
    p_T - p_robot (m). atan2 replaces the paper's arctan(e_y / e_x), which loses the quadrant [X]."""
    return length(error), math.atan2(error[1], error[0])


@jit
def speed_ratio(v_target, v_robot):
    """b = v_T / v (1), the ratio of eqs. (11)-(12) [P]; 0 where the robot is at rest (then
    v_T = 0 too under eq. 20a, and pure pursuit is the right limit) [X]."""
    return v_target / v_robot if v_robot > 0.0 else 0.0


@jit
def setpoint_angle(gamma, theta_t, b):
    """Set-point heading theta_S (rad), eq. (12) [P]: gamma + arcsin(b sin(theta_T - gamma)).

    It keeps the line of sight fixed (gamma_dot = 0, eq. 11); the arcsin branch keeps the heading
    within +-90 deg of the line of sight (the closing branch). Where |b sin(theta_T - gamma)| > 1
    the node outruns the robot and eq. (12) has no solution: the set-point falls back to pure
    pursuit, theta_S = gamma [X], which makes d_S_dot (eq. 6) as negative as the speeds allow.
    Returns (theta_s rad, unreachable bool)."""
    arg = b * math.sin(theta_t - gamma)
    # 1e-9 absorbs rounding of b = v_T / v at v = v_T; beyond that the node is genuinely faster.
    if abs(arg) > 1.0 + 1e-9:
        return gamma, True
    return gamma + math.asin(min(max(arg, -1.0), 1.0)), False


@jit
def attraction_setpoint(error, theta_t, v_target, v_robot):
    """Attraction set-point (theta_S rad, d_S m, unreachable bool) of eq. (12) [P].

    error = p_T - p_robot (m), robot frame; theta_t (rad) node heading; v_target, v_robot (m/s),
    the robot speed being the one it is commanded in the same period, after every speed limit,
    so that b = v_T / v is the ratio it actually runs at. No freeze near the node: where d_S is
    tiny, gamma is still the exact line of sight (eq. 12 keeps it constant), not noise."""
    d_s, gamma = line_of_sight(error)
    theta_s, unreachable = setpoint_angle(gamma, theta_t, speed_ratio(v_target, v_robot))
    return theta_s, d_s, unreachable


@jit
def setpoint_rate(theta_s, theta_s_prev, own_rotation, dt):
    """omega_S (rad/s) by finite difference over dt (s) of a set-point given in the robot frame [X].

    The world-frame set-point is theta_S + theta_robot: its change is the change seen in the robot
    frame plus the robot's own rotation own_rotation (rad) over the period (exact, as the world
    integrates the unicycle exactly). Wrapped: crossing +-pi gives a small rate, no 2 pi / dt spike."""
    return wrap(theta_s + own_rotation - theta_s_prev) / dt
