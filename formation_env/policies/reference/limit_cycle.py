"""Obstacle avoidance by limit cycles (paper Sec. III-B, eqs. 17-19 and Algorithm 2).

Elementwise over any batch shape (B, N) or (B, N, M); vectors carry a trailing axis of 2.
Lengths in m, angles in rad. Positions are relative to the obstacle centre, (x_s, y_s) =
p_robot - O, in any frame that is a proper rotation of the world frame: the field is rotation
equivariant, so its angle shifts by the frame rotation and its turn rate is unchanged.
Direction flag s = +1 for clockwise (CW), -1 for counter-clockwise (CCW).
"""

from __future__ import annotations

import numpy as np

from .vectors import dot, matvec


def influence_radius(r_obstacle, r_robot, delta):
    """Radius R_I = R_O + R_R + Delta (m) of the obstacle's circle of influence [P Sec. III-B]."""
    return r_obstacle + r_robot + delta


def obstacle_frame(rel, target_rel):
    """Robot coordinates (x_o, y_o) (m) in the obstacle frame of Algorithm 2.

    rel (..., 2) = p_robot - O; target_rel (..., 2) = p_T - O. X_O points from the obstacle
    centre toward the target (our reading: the paper only says the axis passes through both),
    Y_O is X_O turned by +90 deg. A target on the centre leaves X_O undefined; +x is used.
    """
    norm = np.hypot(target_rel[..., 0], target_rel[..., 1])
    safe = np.where(norm > 0.0, norm, 1.0)
    ex = np.where(norm > 0.0, target_rel[..., 0] / safe, 1.0)
    ey = np.where(norm > 0.0, target_rel[..., 1] / safe, 0.0)
    x_o = rel[..., 0] * ex + rel[..., 1] * ey
    y_o = -rel[..., 0] * ey + rel[..., 1] * ex
    return x_o, y_o


def avoidance_direction(y_o):
    """Direction s of Algorithm 2: CW (+1) if y_o > 0, CCW (-1) otherwise; y_o = 0 picks CW.

    With X_O toward the target this is the short way round: a robot above the obstacle-target
    line passes over the top.
    """
    return np.where(y_o >= 0.0, 1, -1).astype(np.int64)


def cycle_radius(r_influence, x_o, xi):
    """Limit-cycle radius R_c (m) and phase of Algorithm 2.

    x_o < 0 (robot on the far side of the obstacle from the target): attractive phase,
    R_c = R_I - xi; otherwise repulsive phase, R_c = R_I + xi, so that the robot leaves the circle
    of influence smoothly instead of riding on R_I (which would make the controllers chatter).
    Returns (r_c, repulsive bool).
    """
    repulsive = x_o >= 0.0
    return np.where(repulsive, r_influence + xi, r_influence - xi), repulsive


def _scaled(rel, r_c, normalized):
    """Positions in the field's length unit: R_c (normalized form) or 1 m (paper-verbatim)."""
    unit = np.where(normalized, r_c, 1.0)
    return rel / unit[..., None], np.where(normalized, 1.0, r_c), unit


def cycle_field(rel, s, r_c, mu=1.0, normalized=True):
    """Limit-cycle vector field f (..., 2), eqs. (17) CW / (18) CCW.

    f = (s y + mu x g, -s x + mu y g), g = c^2 - x^2 - y^2, with lengths in units of R_c and c = 1
    (normalized, scale-free) or in metres and c = R_c (paper-verbatim, mu = 1 gives eqs. 17/18
    exactly). In metres the radial/tangential ratio g carries m^2, so the same equations behave
    differently in m and cm; the normalized form has the circle r = R_c as a stable orbit with a
    unit-free approach rate. f is unitless (normalized) or in m (verbatim); only its direction
    is used as the set-point, eq. (19).
    """
    p, c, _ = _scaled(rel, r_c, normalized)
    x, y = p[..., 0], p[..., 1]
    g = c * c - x * x - y * y
    return np.stack([s * y + mu * x * g, -s * x + mu * y * g], -1)


def cycle_jacobian(rel, s, r_c, mu=1.0, normalized=True):
    """Jacobian d f / d rel (..., 2, 2) of `cycle_field` with respect to the position in metres.

    In field units J = [[mu (g - 2x^2), s - 2 mu x y], [-s - 2 mu x y, mu (g - 2 y^2)]]; dividing
    by the length unit converts to d f / d(m).
    """
    p, c, unit = _scaled(rel, r_c, normalized)
    x, y = p[..., 0], p[..., 1]
    g = c * c - x * x - y * y
    j = np.empty(x.shape + (2, 2))
    j[..., 0, 0] = mu * (g - 2.0 * x * x)
    j[..., 0, 1] = s - 2.0 * mu * x * y
    j[..., 1, 0] = -s - 2.0 * mu * x * y
    j[..., 1, 1] = mu * (g - 2.0 * y * y)
    return j / unit[..., None, None]


def cycle_setpoint(rel, s, r_c, mu=1.0, normalized=True):
    """Avoidance set-point heading theta_S (rad), eq. (19) with atan2: the field's direction.

    At the obstacle centre (|rel| < 1e-6 m) the field vanishes and atan2(0, 0) says nothing; the
    returned angle is then 0, i.e. the robot frame's heading when rel is given in that frame.
    """
    f = cycle_field(rel, s, r_c, mu, normalized)
    return np.arctan2(f[..., 1], f[..., 0])


def compensated_setpoint(rel, rel_velocity, s, r_c, v_robot, v_obstacle, mu=1.0, normalized=True):
    """Set-point heading, its analytic rate and the speed for a possibly moving obstacle.

    rel (..., 2) = p_robot - O (m); rel_velocity (..., 2) = robot velocity - obstacle velocity
    (m/s); v_robot (...) the speed from eq. (20a) (m/s); v_obstacle (..., 2) obstacle velocity
    (m/s), zero for static obstacles. The desired velocity is u = v_robot f/|f| + v_obstacle, so
    that the motion *relative to the obstacle* follows the limit cycle (without the added
    velocity two robots avoiding each other orbit one another and drift off together). For a
    static obstacle u is parallel to f and this is exactly eq. (19).

    The rate is d atan2(u) / dt = (u x u_dot) / |u|^2 with u_dot = v_robot d(f/|f|)/dt,
    f_dot = J rel_velocity (J from `cycle_jacobian`), speeds held constant over the period
    (paper_spec section 8; reduces to (f x f_dot) / |f|^2 for static obstacles).
    Returns (theta_s rad, omega_s rad/s, speed |u| m/s).
    """
    f = cycle_field(rel, s, r_c, mu, normalized)
    f_dot = matvec(cycle_jacobian(rel, s, r_c, mu, normalized), rel_velocity)
    norm = np.hypot(f[..., 0], f[..., 1])
    singular = norm < 1e-12
    safe = np.where(singular, 1.0, norm)[..., None]
    f_hat = np.where(singular[..., None], 0.0, f / safe)
    f_hat_dot = (f_dot - f_hat * dot(f_hat, f_dot)[..., None]) / safe
    v = np.asarray(v_robot, dtype=float)[..., None]
    u = v * f_hat + v_obstacle
    u_dot = v * f_hat_dot
    speed2 = dot(u, u)
    # u = 0 (robot at rest next to a static obstacle, or cancelling a moving one) has no
    # direction: fall back to the bare field, eq. (19), and its rate.
    still = speed2 < 1e-18
    u = np.where(still[..., None], f_hat, u)
    u_dot = np.where(still[..., None], f_hat_dot, u_dot)
    u2 = np.where(still, np.maximum(dot(u, u), 1e-300), speed2)
    theta_s = np.arctan2(u[..., 1], u[..., 0])
    omega_s = np.where(singular, 0.0, (u[..., 0] * u_dot[..., 1] - u[..., 1] * u_dot[..., 0]) / u2)
    return theta_s, omega_s, np.sqrt(speed2)
