"""The control law shared by both controllers (paper Sec. IV, eqs. 20-23) and its saturation.

Elementwise over any batch shape, e.g. (B, N). Lengths in m, speeds in m/s, angles in rad,
turn rates in rad/s, times in s. Only the set-point (P_S, theta_S, omega_S) changes between the
attraction and avoidance controllers; everything here is common to both [P].
"""

from __future__ import annotations

import numpy as np

from ..world import wrap_angle


def linear_speed(d_s, v_target, v_max, sigma):
    """Linear speed v (m/s), eq. (20a): v_max - (v_max - v_T) exp(-d_S^2 / sigma^2).

    d_S (m) is the distance to the set-point position P_S; far away v -> v_max, at P_S v = v_T,
    so the robot is never slower than its node (b <= 1 in eq. 12). The OCR of the exponent is
    unreadable; d_S^2 / sigma^2 is our dimensionally clean reading.
    """
    return v_max - (v_max - v_target) * np.exp(-np.square(d_s) / sigma**2)


def heading_error(theta_s, theta):
    """theta~ = theta_S - theta (rad), eq. (21), wrapped to (-pi, pi] so that a set-point crossing
    +-pi never asks for a full turn."""
    return wrap_angle(theta_s - theta)


def turn_rate(omega_s, theta_tilde, k1):
    """Turn rate omega (rad/s), eq. (20b): omega_S + k1 theta~. Unsaturated it gives
    theta~_dot = -k1 theta~ (eq. 22), hence V_dot = -k1 theta~^2 (eq. 23)."""
    return omega_s + k1 * theta_tilde


def lyapunov(theta_tilde):
    """Lyapunov function V = theta~^2 / 2 (rad^2), eq. (23)."""
    return 0.5 * np.square(theta_tilde)


def setpoint_rate(theta_s, theta_s_prev, own_rotation, dt):
    """omega_S (rad/s) by finite difference of a set-point given in the robot frame.

    A world-frame set-point is theta_S + theta_robot, so its change over the period is the
    change seen in the robot frame plus the robot's own rotation own_rotation = omega_prev dt
    (rad; exact because the world integrates the unicycle exactly). The difference is wrapped,
    so a set-point crossing +-pi gives a small rate, never a 2 pi / dt spike.
    """
    return wrap_angle(theta_s + own_rotation - theta_s_prev) / dt


def turn_before_go(v, theta_tilde):
    """v max(0, cos theta~) (m/s): slow down while the heading error is large and stop while it
    exceeds 90 deg, so a late, head-on avoidance turns on the spot instead of driving into the
    margin [X]. Used in avoidance only: in attraction it would break v >= v_T (b <= 1)."""
    return v * np.maximum(0.0, np.cos(theta_tilde))


def clearance_speed(v, bearing_cos, gap, alpha, allowance=0.0):
    """Speed barrier [X]: the largest v <= the given v (m/s) whose approach rate toward every body,
    v cos(beta), stays within alpha gap + allowance, so the surface gap can only shrink like
    exp(-alpha t) and never closes.

    v (...) m/s; bearing_cos (..., M) cos of the angle between the heading and the direction to
    body k; gap (..., M) surface gap (m); alpha (1/s), 0 switches the barrier off; allowance
    (..., M) m/s the body's own speed away from the robot (negative when it comes closer). Bodies
    behind the robot (cos beta <= 0) impose nothing, so a robot can always turn away and leave.
    Inactive far from bodies: with alpha = 4 /s it bites only within v / alpha ~ 4 cm.
    """
    if alpha <= 0.0:
        return v
    ahead = bearing_cos > 1e-9
    limit = np.where(ahead, (alpha * gap + allowance) / np.where(ahead, bearing_cos, 1.0), np.inf)
    return np.minimum(v, np.maximum(limit.min(-1, initial=np.inf), 0.0))


def saturate(v, omega, omega_max, v_wheel_max, wheel_base):
    """Clip omega to +-omega_max, then scale v down so both wheel speeds |v +- omega L/2| stay
    within v_wheel_max (m/s) [X]. omega is kept: the heading loop carries the Lyapunov argument.
    Returns (v, omega)."""
    omega = np.clip(omega, -omega_max, omega_max)
    room = np.maximum(v_wheel_max - 0.5 * np.abs(omega) * wheel_base, 0.0)
    return np.clip(v, -room, room), omega
