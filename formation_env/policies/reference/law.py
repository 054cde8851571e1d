"""The control law shared by attraction and avoidance (paper Sec. IV, eqs. 20-23), its saturation
and our speed limits, for one robot: compiled scalar functions (numba, `formation_env.sim.jit`),
callable from Python as they are. Only the set-point (P_S, theta_S, omega_S) differs between the
two controllers; eqs. 20-23 are common to both [P]. Lengths in m, speeds in m/s, angles in rad,
turn rates in rad/s, times in s. Tags: [P] the paper's equation or rule, [X] ours.
"""

from __future__ import annotations

import math

from ...sim.jit import jit, wrap
from .vectors import length


@jit
def linear_speed(d_s, v_target, v_max, sigma):
    """Linear speed v (m/s), eq. (20a) [P]: v_max - (v_max - v_T) exp(-d_S^2 / sigma^2), d_S (m)
    the distance to the set-point position P_S, sigma (m): v -> v_max far away, v = v_T at P_S, so
    the robot is never slower than its node (b <= 1 in eq. 12). The OCR of the exponent is
    unreadable; d_S^2 / sigma^2 is our dimensionally clean reading [X]."""
    return v_max - (v_max - v_target) * math.exp(-(d_s * d_s) / (sigma * sigma))


@jit
def approach_speed(d_s, v_target, gain):
    """Final-approach speed floor v_T + k_f d_S (m/s) [X], k_f = gain (1/s). Eq. (20a) alone closes
    the last centimetres like v - v_T ~ d_S^2 / sigma^2, algebraically (~1/t: 4-6 mm are left
    after 60 s); a speed excess proportional to d_S closes them exponentially, at rate ~k_f along
    the line of sight, and keeps v >= v_T (b <= 1). Idle beyond d_S ~ k_f sigma^2 / (v_max - v_T)."""
    return v_target + gain * d_s


@jit
def heading_error(theta_s, theta):
    """theta~ = theta_S - theta (rad), eq. (21) [P], wrapped to (-pi, pi] [X] so that a set-point
    crossing +-pi never asks for a full turn."""
    return wrap(theta_s - theta)


@jit
def turn_rate(omega_s, theta_tilde, k1):
    """Turn rate omega (rad/s), eq. (20b) [P]: omega_S + k1 theta~, k1 (1/s). Unsaturated it gives
    theta~_dot = -k1 theta~ (eq. 22), hence V_dot = -k1 theta~^2 (eq. 23)."""
    return omega_s + k1 * theta_tilde


@jit
def lyapunov(theta_tilde):
    """Lyapunov function V = theta~^2 / 2 (rad^2), eq. (23) [P]."""
    return 0.5 * (theta_tilde * theta_tilde)


@jit
def turn_before_go(v, theta_tilde):
    """v max(0, cos theta~) (m/s) [X]: slow down while the heading error is large and stop while it
    exceeds 90 deg, so a late, head-on avoidance turns on the spot instead of driving into the
    margin. Used in avoidance only: in attraction it would break v >= v_T (b <= 1)."""
    return v * max(0.0, math.cos(theta_tilde))


@jit
def approach_limit(xy, vel, gap, is_robot, alpha):
    """The largest speed (m/s) along the heading (+x, robot frame) at which the approach rate to
    one body stays within alpha gap (+ the body's own speed away from the robot) [X]; inf for a
    body behind or beside the robot, which imposes nothing (a robot can always turn away). xy (m)
    the body's centre and vel (m/s) its velocity, robot frame; gap (m) the surface gap this robot
    may close; alpha (1/s). A robot reacts in turn, so it is credited no speed away."""
    x, y = xy
    dist = length(xy)
    bearing = x / dist if dist > 0.0 else x  # cos of the body's bearing from the heading
    if not bearing > 1e-9:
        return math.inf
    away = 0.0 if is_robot else (vel[0] * x + vel[1] * y) / dist
    return (alpha * gap + away) / bearing


@jit
def barrier_speed(bodies, r_robot, alpha, margin):
    """Speed barrier [X]: (v, slot): the largest v (m/s, >= 0) whose approach rate v cos(beta)
    toward every observed body stays within alpha gap, so that a surface gap can only shrink like
    exp(-alpha t) and never closes, and the slot of the body that sets it (-1: none); v = inf
    when alpha (1/s) is 0 (off) or nothing is ahead. bodies (K,) `selection.BODY` as observed (not
    clustered), robot frame; r_robot (m) own radius; margin (m) the gap kept free. Robots share a
    gap (each closes at most half of it). Idle far from bodies: with alpha = 4 /s it bites only
    within v / alpha ~ 4 cm."""
    if not alpha > 0.0:
        return math.inf, -1
    lowest, slot = math.inf, -1
    for j in range(len(bodies)):
        body = bodies[j]
        if body.mask:
            gap = (0.5 if body.robot else 1.0) * (length((body.x, body.y)) - body.radius - r_robot - margin)
            limit = approach_limit((body.x, body.y), (body.vx, body.vy), gap, body.robot, alpha)
            if limit < lowest:
                lowest, slot = limit, j
    return max(lowest, 0.0), slot


@jit
def saturate(v, omega, omega_max, v_wheel_max, wheel_base):
    """Clip omega to +-omega_max (rad/s), then scale v down so both wheel speeds |v +- omega L/2|
    stay within v_wheel_max (m/s), L = wheel_base (m) [X]. omega is kept: the heading loop carries
    the Lyapunov argument. Returns (v, omega)."""
    omega = min(max(omega, -omega_max), omega_max)
    room = max(v_wheel_max - 0.5 * abs(omega) * wheel_base, 0.0)
    return min(max(v, -room), room), omega
