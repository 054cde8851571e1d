"""Attraction to a dynamical target (paper Sec. III-A, eqs. 3-16).

All functions are elementwise over any batch shape, e.g. (B, N) worlds x robots. Angles in rad,
lengths in m, speeds in m/s. Frames do not matter as long as every angle and vector is given
in the same one; the reference policy uses the robot frame (robot at the origin, heading 0).
"""

from __future__ import annotations

import numpy as np


def line_of_sight(error):
    """Distance d_S (m), eq. (4), and line-of-sight angle gamma (rad), eq. (7) with atan2.

    error (..., 2) = p_T - p_robot (m). Returns (d_s, gamma), each of shape error.shape[:-1].
    atan2 replaces the paper's arctan(e_y / e_x), which loses the quadrant.
    """
    ex, ey = error[..., 0], error[..., 1]
    return np.hypot(ex, ey), np.arctan2(ey, ex)


def speed_ratio(v_target, v_robot):
    """b = v_T / v (1), the ratio in eqs. (11)-(12); 0 where the robot is at rest (then v_T = 0 too
    under eq. 20a, and pure pursuit is the right limit)."""
    v_robot = np.asarray(v_robot, dtype=float)
    safe = np.where(v_robot > 0.0, v_robot, 1.0)
    return np.where(v_robot > 0.0, np.asarray(v_target, dtype=float) / safe, 0.0)


def setpoint_angle(gamma, theta_t, b):
    """Set-point heading theta_S (rad), eq. (12): gamma + arcsin(b sin(theta_T - gamma)).

    It keeps the line of sight fixed (gamma_dot = 0, eq. 11); the arcsin branch keeps the
    heading within +-90 deg of the line of sight (the closing branch). Where
    |b sin(theta_T - gamma)| > 1 the node outruns the robot and eq. (12) has no solution: there
    the set-point falls back to pure pursuit, theta_S = gamma, which makes d_S_dot (eq. 6) as
    negative as the speeds allow. Returns (theta_s, unreachable) with unreachable a bool array.
    """
    arg = b * np.sin(theta_t - gamma)
    # 1e-9 absorbs rounding of b = v_T / v at v = v_T; beyond that the node is genuinely faster.
    unreachable = np.abs(arg) > 1.0 + 1e-9
    theta_s = gamma + np.arcsin(np.clip(arg, -1.0, 1.0))
    return np.where(unreachable, gamma, theta_s), unreachable


def attraction_setpoint(error, theta_t, v_target, v_robot, eps_d, theta_robot=0.0):
    """Attraction set-point (theta_S rad, d_S m, frozen bool, unreachable bool) of eq. (12).

    error (..., 2) = p_T - p_robot (m); theta_t (rad) node heading; v_target, v_robot (m/s), the
    robot speed being the one commanded in the same period (eq. 20a) so that b <= 1 holds.
    Within eps_d (m) of the node gamma is dominated by noise, so the set-point freezes to the
    node heading theta_T (or to the robot's own heading theta_robot when the node is at rest).
    """
    d_s, gamma = line_of_sight(error)
    theta_s, unreachable = setpoint_angle(gamma, theta_t, speed_ratio(v_target, v_robot))
    frozen = d_s < eps_d
    rest = np.where(np.asarray(v_target) > 0.0, theta_t, theta_robot)
    theta_s = np.where(frozen, rest, theta_s)
    return theta_s, d_s, frozen, unreachable & ~frozen
