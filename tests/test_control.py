"""The reference controller's per-robot functions (no environment): the paper's equations and our
rules, called from Python as they are (they are the compiled ones)."""

from __future__ import annotations

import ast
import inspect
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_env.policies import unit_action
from formation_env.policies.reference import attraction, driver, law, limit_cycle, params, policy, selection, vectors
from formation_env.policies.reference.attraction import (
    attraction_setpoint,
    line_of_sight,
    setpoint_angle,
    setpoint_rate,
    speed_ratio,
)
from formation_env.policies.reference.driver import Limits, Past
from formation_env.policies.reference.law import (
    approach_speed,
    approach_limit,
    barrier_speed,
    heading_error,
    linear_speed,
    lyapunov,
    saturate,
    turn_before_go,
    turn_rate,
)
from formation_env.policies.reference.limit_cycle import (
    Cycle,
    avoidance_direction,
    compensation,
    cycle_field,
    cycle_jacobian,
    cycle_radius,
    cycle_setpoint,
    cycle_setpoint_rate,
    influence_radius,
    obstacle_frame,
)
from formation_env.policies.reference.params import Gains, ReferenceParams
from formation_env.policies.reference.selection import (
    BODY,
    candidates,
    closest_hindering,
    cluster_obstacles,
    narrow_passages,
    match_body,
    record_switch,
    segment_hits_disk,
    select,
    shadow_target,
)
from formation_env.sim.jit import arc, wrap

angles = st.floats(-np.pi, np.pi)
MODULES = (attraction, driver, law, limit_cycle, params, policy, selection, vectors)


# --- attraction, eqs. (4)-(16) --------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(x=st.floats(-2, 2), y=st.floats(-2, 2), theta_t=angles, v_t=st.floats(0.0, 0.1), extra=st.floats(0.005, 0.1))
def test_eq12_keeps_line_of_sight_constant_for_a_straight_target(x, y, theta_t, v_t, extra):
    """gamma_dot = 0 (eq. 11): robot on theta_S and target on its straight line keep gamma fixed."""
    if np.hypot(x, y) < 0.05:
        return
    v = v_t + extra  # b < 1 as eq. (20a) guarantees
    d0, gamma0 = line_of_sight((x, y))
    theta_s, unreachable = setpoint_angle(gamma0, theta_t, v_t / v)
    assert not unreachable
    # eq. (10) evaluated at the set-point
    gamma_dot = (v_t * np.sin(theta_t - gamma0) - v * np.sin(theta_s - gamma0)) / d0
    assert abs(gamma_dot) < 1e-9
    # and along the motion: both move straight for a time short of the meeting point
    t = 0.5 * d0 / (v + v_t)
    e_t = np.array([x, y]) + t * (v_t * np.array([np.cos(theta_t), np.sin(theta_t)])
                                  - v * np.array([np.cos(theta_s), np.sin(theta_s)]))
    assert abs(wrap(line_of_sight(tuple(e_t))[1] - gamma0)) < 1e-9


@given(gamma=angles, dev=st.floats(-np.pi / 2 + 1e-6, np.pi / 2 - 1e-6))
def test_eq15_setpoint_equals_target_heading_at_b1_for_an_escaping_target(gamma, dev):
    theta_t = gamma + dev  # |theta_T - gamma| < pi/2: escaping target
    theta_s, _ = setpoint_angle(gamma, theta_t, 1.0)
    assert abs(wrap(theta_s - theta_t)) < 1e-9


@given(gamma=angles, dev=st.floats(np.pi / 2 + 1e-6, 3 * np.pi / 2 - 1e-6))
def test_eq16_mirrored_heading_for_an_approaching_target(gamma, dev):
    theta_t = gamma + dev
    theta_s, _ = setpoint_angle(gamma, theta_t, 1.0)
    assert abs(wrap(theta_s - (np.pi - theta_t + 2 * gamma))) < 1e-9


def test_eq12_distance_decreases_for_both_target_cases():
    """eqs. (13)-(14): with b < 1 the set-point makes d_S_dot < 0, escaping or approaching."""
    rng = np.random.default_rng(0)
    v_t, v = 0.04, 0.1
    for e, theta_t in zip(rng.uniform(-1, 1, (1000, 2)), rng.uniform(-np.pi, np.pi, 1000)):
        theta_s, d_s, unreachable = attraction_setpoint(tuple(e), theta_t, v_t, v)
        gamma = np.arctan2(e[1], e[0])
        assert not unreachable and d_s == pytest.approx(np.hypot(*e))
        assert v_t * np.cos(gamma - theta_t) - v * np.cos(gamma - theta_s) < 0  # eq. (6)


def test_unreachable_node_falls_back_to_pure_pursuit_and_no_freeze_near_the_node():
    # node faster than the robot, moving across the line of sight: eq. (12) has no solution
    theta_s, _, unreachable = attraction_setpoint((1.0, 0.0), np.pi / 2, 0.2, 0.1)
    assert unreachable and theta_s == 0.0
    # 2 mm from the node eq. (12) still holds: no freeze to the node heading
    e = (0.001, 0.002)
    theta_s, d_s, unreachable = attraction_setpoint(e, 0.7, 0.04, 0.05)
    gamma = math.atan2(e[1], e[0])
    assert not unreachable and theta_s == pytest.approx(gamma + math.asin(0.8 * math.sin(0.7 - gamma)))
    assert speed_ratio(0.04, 0.0) == 0.0 and speed_ratio(0.04, 0.08) == 0.5


def test_final_approach_floor_closes_the_last_millimetres_exponentially():
    """eq. (20a) alone leaves v - v_T ~ d^2 / sigma^2 near the node (algebraic closing); the floor
    v_T + k_f d closes at rate k_f."""
    v_t, v_max, sigma, k_f = 0.042, 0.15, 0.15, 0.3
    for d in (0.005, 0.001, 1e-4):
        paper = linear_speed(d, v_t, v_max, sigma) - v_t
        assert paper == pytest.approx((v_max - v_t) * d * d / sigma**2, rel=1e-2)
        assert approach_speed(d, v_t, k_f) - v_t == pytest.approx(k_f * d) and k_f * d > 10 * paper


# --- limit cycles, eqs. (17)-(19), Algorithm 2 ------------------------------------------------
def _follow_field(p0, cycle, speed=0.1, dt=0.005, steps=8000):
    """Integrate p_dot = speed f/|f| (RK4) and return the trajectory (steps+1, 2)."""
    def vel(p):
        f = np.array(cycle_field((p[0], p[1]), cycle))
        return speed * f / np.linalg.norm(f)

    out = [np.asarray(p0, float)]
    p = out[0]
    for _ in range(steps):
        k1 = vel(p)
        k2 = vel(p + 0.5 * dt * k1)
        k3 = vel(p + 0.5 * dt * k2)
        k4 = vel(p + dt * k3)
        p = p + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(p)
    return np.array(out)


@pytest.mark.parametrize("normalized", [True, False])
@pytest.mark.parametrize("s", [1.0, -1.0])
@pytest.mark.parametrize("start", [0.3, 2.0])
def test_limit_cycle_converges_to_rc_in_the_chosen_direction(normalized, s, start):
    r_c = 0.16
    # In metres the radial term (R_c^2 - r^2 ~ 0.02 m^2) is weak against the rotation: the orbit
    # is reached after tens of metres of path (the unit pitfall of paper_spec section 6).
    steps, dt = (8000, 0.005) if normalized else (30000, 0.02)
    traj = _follow_field([start * r_c, 0.0], Cycle(s, r_c, 1.0, normalized), dt=dt, steps=steps)
    r = np.linalg.norm(traj, axis=-1)
    assert abs(r[-1] - r_c) < 1e-3
    turn = np.unwrap(np.arctan2(traj[:, 1], traj[:, 0]))
    assert (np.sign(np.diff(turn[-500:])) == -s).all()  # CW (s = +1): polar angle decreases


def test_normalized_form_is_eq17_in_units_of_rc():
    rel, r_c = (0.05, -0.12), 0.16
    f_m = cycle_field((rel[0] / r_c, rel[1] / r_c), Cycle(1.0, 1.0, 1.0, False))  # metres form with R_c = 1
    f_n = cycle_field(rel, Cycle(1.0, r_c, 1.0, True))
    np.testing.assert_allclose(f_m, f_n, rtol=1e-12)
    x, y = rel
    np.testing.assert_allclose(cycle_field(rel, Cycle(-1.0, r_c, 1.0, False)),
                               [-y + x * (r_c**2 - x * x - y * y), x + y * (r_c**2 - x * x - y * y)])  # eq. (18)
    theta, speed = cycle_setpoint(rel, Cycle(1.0, r_c, 1.0, True), 0.1, (0.0, 0.0))
    assert theta == pytest.approx(np.arctan2(f_n[1], f_n[0])) and speed == pytest.approx(0.1)  # eq. (19)


def test_jacobian_matches_finite_difference_of_the_field():
    rng = np.random.default_rng(3)
    for normalized in (True, False):
        for _ in range(50):
            rel, h = tuple(rng.uniform(-0.4, 0.4, 2)), 1e-7
            cycle = Cycle(float(rng.choice([1.0, -1.0])), 0.16, 1.3, normalized)
            jac = np.array(cycle_jacobian(rel, cycle))
            for k in range(2):
                step = np.eye(2)[k] * h
                fd = (np.array(cycle_field(tuple(rel + step), cycle)) - np.array(cycle_field(tuple(rel - step), cycle)))
                np.testing.assert_allclose(jac[:, k], fd / (2 * h), rtol=1e-5, atol=1e-6)


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-0.4, 0.4), y=st.floats(-0.4, 0.4), s=st.sampled_from([1.0, -1.0]), normalized=st.booleans(),
       heading=angles, v=st.floats(0.01, 0.15), vox=st.floats(-0.05, 0.05), voy=st.floats(-0.05, 0.05),
       mu=st.floats(0.5, 2.0))
def test_analytic_setpoint_rate_matches_finite_difference(x, y, s, normalized, heading, v, vox, voy, mu):
    if np.hypot(x, y) < 0.02:
        return
    cycle, v_obs = Cycle(s, 0.16, mu, normalized), (vox, voy)
    rel_vel = (v * np.cos(heading) - vox, v * np.sin(heading) - voy)
    _, speed = cycle_setpoint((x, y), cycle, v, v_obs)
    if speed < 0.02:  # u nearly cancels: the angle is ill-conditioned
        return
    omega_s = cycle_setpoint_rate((x, y), rel_vel, cycle, v, v_obs)
    h = 1e-6
    plus = cycle_setpoint((x + h * rel_vel[0], y + h * rel_vel[1]), cycle, v, v_obs)[0]
    minus = cycle_setpoint((x - h * rel_vel[0], y - h * rel_vel[1]), cycle, v, v_obs)[0]
    fd = wrap(plus - minus) / (2 * h)
    assert abs(omega_s - fd) < 1e-4 * max(1.0, abs(fd))


def test_static_obstacle_compensation_is_eq19_and_the_field_vanishes_at_the_centre():
    cycle = Cycle(1.0, 0.16, 1.0, True)
    for rel in ((0.1, 0.05), (-0.2, 0.3)):
        f = cycle_field(rel, cycle)
        theta, speed = cycle_setpoint(rel, cycle, 0.1, (0.0, 0.0))
        assert theta == pytest.approx(np.arctan2(f[1], f[0])) and speed == pytest.approx(0.1)
    assert cycle_setpoint((0.0, 0.0), cycle, 0.1, (0.0, 0.0)) == (0.0, 0.0)  # no direction, no speed
    assert cycle_setpoint_rate((0.0, 0.0), (0.1, 0.0), cycle, 0.1, (0.0, 0.0)) == 0.0
    # a moving obstacle: the desired velocity is v f/|f| + v_O, the robot orbits it relative to it
    theta, speed = cycle_setpoint((0.1, 0.0), cycle, 0.1, (0.05, 0.0))
    f = np.array(cycle_field((0.1, 0.0), cycle))
    u = 0.1 * f / np.linalg.norm(f) + [0.05, 0.0]
    assert theta == pytest.approx(np.arctan2(u[1], u[0])) and speed == pytest.approx(np.linalg.norm(u))


def test_velocity_compensation_modes():
    vel = (0.03, -0.04)
    assert compensation((0.1, 0.0), vel, False, limit_cycle.APPROACH) == vel  # obstacles: all of it
    assert compensation((0.1, 0.0), vel, True, limit_cycle.FULL) == vel
    assert compensation((0.1, 0.0), vel, True, limit_cycle.NONE) == (0.0, 0.0)
    assert compensation((0.1, 0.0), vel, False, limit_cycle.OFF) == (0.0, 0.0)
    # a robot at -x of us (rel = +x) coming closer at 0.03 m/s: only that approach is compensated
    assert compensation((0.1, 0.0), vel, True, limit_cycle.APPROACH) == pytest.approx((0.03, 0.0))
    assert compensation((-0.1, 0.0), vel, True, limit_cycle.APPROACH) == (0.0, 0.0)  # moving away


def test_algorithm2_direction_and_phase():
    obstacle, target = np.array([0.0, 0.0]), np.array([1.0, 0.0])
    above_behind = np.array([-0.2, 0.05])
    x_o, y_o = obstacle_frame(tuple(above_behind - obstacle), tuple(target - obstacle))
    assert x_o < 0 < y_o and avoidance_direction(y_o) == 1  # over the top, clockwise
    r_c, repulsive = cycle_radius(0.2, x_o, 0.01)
    assert r_c == pytest.approx(0.19) and not repulsive  # attractive phase R_I - xi
    x_o, y_o = obstacle_frame((0.1, -0.2), tuple(target - obstacle))
    assert avoidance_direction(y_o) == -1
    r_c, repulsive = cycle_radius(0.2, x_o, 0.01)
    assert r_c == pytest.approx(0.21) and repulsive  # escape: R_I + xi
    # the frame turns with the target: a target straight above makes "above" the x axis
    x_o, y_o = obstacle_frame((0.1, 0.0), (0.0, 1.0))
    assert x_o == pytest.approx(0.0) and y_o == pytest.approx(-0.1)
    assert obstacle_frame((0.1, 0.2), (0.0, 0.0)) == (0.1, 0.2)  # target on the centre: X_O = +x
    assert influence_radius(0.06, 0.065, 0.04) == pytest.approx(0.165)


# --- control law, eqs. (20)-(23) -------------------------------------------------------------
def test_eq20a_speed_blends_from_vmax_to_vt():
    assert linear_speed(10.0, 0.042, 0.15, 0.15) == pytest.approx(0.15)
    assert linear_speed(0.0, 0.042, 0.15, 0.15) == pytest.approx(0.042)
    assert linear_speed(0.15, 0.042, 0.15, 0.15) == pytest.approx(0.15 - 0.108 / np.e)


@settings(max_examples=200, deadline=None)
@given(d=st.floats(0.0, 3.0), v_t=st.one_of(st.just(0.0), st.floats(1e-4, 0.15)), gamma=angles, theta_t=angles)
def test_eq20a_speed_keeps_b_at_most_one(d, v_t, gamma, theta_t):
    """The robot is never slower than its node under eq. (20a), so b <= 1 and eq. (12) has a
    solution whatever the geometry. Rounding can put v an ulp of v_max below v_T at the node,
    b = 1 + O(ulp(v_max) / v_T): the fallback's 1e-9 allowance absorbs that for any node speed
    above 1e-7 m/s (the node speeds here start at 0.1 mm/s)."""
    v = linear_speed(d, v_t, 0.15, 0.15)
    assert v >= v_t - 1e-15 and speed_ratio(v_t, v) <= 1.0 + 1e-12
    assert not setpoint_angle(gamma, theta_t, speed_ratio(v_t, v))[1]


def test_lyapunov_decreases_under_the_unsaturated_law_limit_cycle():
    """V = theta~^2/2 (eq. 23) decreases along a closed loop on the limit cycle with the analytic
    omega_S, the robot integrated exactly, omega never saturating."""
    r_c, v, k1, dt = 0.16, 0.1, 2.0, 0.01
    cycle = Cycle(1.0, r_c, 1.0, True)
    x, y, theta = -0.3, 0.1, 1.2  # obstacle at the origin, heading far from the set-point
    values = []
    for _ in range(600):
        rel_vel = (v * np.cos(theta), v * np.sin(theta))
        theta_s, _ = cycle_setpoint((x, y), cycle, v, (0.0, 0.0))
        omega_s = cycle_setpoint_rate((x, y), rel_vel, cycle, v, (0.0, 0.0))
        theta_tilde = heading_error(theta_s, theta)
        values.append(lyapunov(theta_tilde))
        omega = turn_rate(omega_s, theta_tilde, k1)
        assert abs(omega) < 4.0
        x, y, theta = arc(x, y, theta, v, omega, dt)
    values = np.array(values)
    assert (np.diff(values) <= 1e-9).all() and values[-1] < 1e-4 * values[0]


def test_lyapunov_decreases_under_the_unsaturated_law_attraction():
    """The same for attraction to a node on a straight line, omega_S by finite difference."""
    v_t, theta_t, dt, k1 = 0.042, 0.3, 0.05, 2.0
    node = np.array([0.8, 0.4])
    x, y, theta = 0.0, 0.0, -0.5
    theta_prev, omega_prev, values = None, 0.0, []
    for _ in range(200):
        e = node - (x, y)
        d, _ = line_of_sight(tuple(e))
        v = linear_speed(d, v_t, 0.15, 0.15)
        theta_s, _, _ = attraction_setpoint(tuple(e), theta_t, v_t, v)
        local = heading_error(theta_s, theta)  # set-point in the robot frame
        omega_s = 0.0 if theta_prev is None else setpoint_rate(local, theta_prev, omega_prev * dt, dt)
        values.append(lyapunov(local))
        omega = turn_rate(omega_s, local, k1)
        assert abs(omega) < 4.0
        x, y, theta = arc(x, y, theta, v, omega, dt)
        node = node + v_t * dt * np.array([np.cos(theta_t), np.sin(theta_t)])
        theta_prev, omega_prev = local, omega
    values = np.array(values)
    # the finite difference lags one period: V shrinks by at least (1 - k1 dt)^2 ~ 0.81 per step
    # up to an O(dt^2) residue, far below the initial value
    assert (values[1:] <= values[:-1] * 0.85 + 1e-6).all() and values[-1] < 1e-6


@settings(max_examples=300, deadline=None)
@given(a=angles, step=st.floats(-0.2, 0.2), own=st.floats(-0.2, 0.2))
def test_wrap_around_never_gives_a_2pi_jump_in_omega(a, step, own):
    dt = 0.05
    after = wrap(a + step - own)  # what the robot frame shows after turning by `own`
    assert setpoint_rate(after, a, own, dt) == pytest.approx(step / dt, abs=1e-6)
    # the heading error of a set-point just across +-pi is small, not ~2 pi
    assert abs(heading_error(np.pi - 0.01, -np.pi + 0.01)) == pytest.approx(0.02)
    assert abs(turn_rate(0.0, heading_error(wrap(a + step), a), 2.0)) <= 2.0 * 0.2 + 1e-9


def test_saturation_keeps_omega_and_scales_v_to_the_wheels():
    assert saturate(0.3, 6.0, 4.0, 0.4, 0.1) == pytest.approx((0.2, 4.0))  # 0.4 - 4 * 0.05: |v +- omega L/2| <= 0.4
    assert saturate(0.1, -1.0, 4.0, 0.4, 0.1) == (0.1, -1.0)
    assert turn_before_go(0.1, 0.0) == 0.1 and turn_before_go(0.1, 2.0) == 0.0
    assert turn_before_go(0.1, np.pi / 3) == pytest.approx(0.05)


def _bodies(xy, radius, robot=None, vel=None):
    """A `selection.BODY` array of observed bodies (every slot holds one)."""
    bodies = np.zeros(len(xy), BODY)
    bodies["x"], bodies["y"] = np.asarray(xy, float).T
    bodies["radius"] = radius
    if vel is not None:
        bodies["vx"], bodies["vy"] = np.asarray(vel, float).T
    bodies["mask"] = True
    bodies["robot"] = False if robot is None else robot
    return bodies


def test_speed_barrier_limits_only_the_approach():
    # a body 1 cm (surface) ahead, beside, behind: only the one ahead limits v, to alpha * gap
    assert approach_limit((0.2, 0.0), (0.0, 0.0), 0.01, False, 4.0) == pytest.approx(0.04)
    assert approach_limit((0.0, 0.2), (0.0, 0.0), 0.01, False, 4.0) == math.inf
    assert approach_limit((-0.2, 0.0), (0.0, 0.0), 0.01, False, 4.0) == math.inf
    r_robot, margin = 0.065, 0.005
    ahead = _bodies([[0.2, 0.0]], [0.2 - 0.01 - r_robot - margin])
    assert barrier_speed(ahead, r_robot, 4.0, margin)[0] == pytest.approx(0.04)
    assert barrier_speed(ahead, r_robot, 0.0, margin)[0] == math.inf  # alpha = 0: off
    robot = _bodies([[0.2, 0.0]], [0.2 - 0.01 - r_robot - margin], robot=[True], vel=[[0.1, 0.0]])
    assert barrier_speed(robot, r_robot, 4.0, margin)[0] == pytest.approx(0.02)  # half of the gap each
    leaving = _bodies([[0.2, 0.0]], [0.2 - 0.01 - r_robot - margin], vel=[[0.03, 0.0]])
    assert barrier_speed(leaving, r_robot, 4.0, margin)[0] == pytest.approx(0.07)  # credited its speed away
    touching = _bodies([[0.2, 0.0]], [0.2 - r_robot])
    assert barrier_speed(touching, r_robot, 4.0, margin)[0] == 0.0  # never negative


def test_unit_action_inverts_the_env_scaling():
    a = unit_action(np.array([0.0, 0.075, 0.15, 0.2]), np.array([-5.0, 0.0, 2.0, 4.0]), 0.15, 4.0)
    np.testing.assert_allclose(a, [[-1, -1], [0, 0], [1, 0.5], [1, 1]])
    np.testing.assert_allclose(unit_action(np.array([-0.075]), np.array([0.0]), 0.15, 4.0, True), [[-0.5, 0]])
    for v, omega in ((0.0, -5.0), (0.075, 0.0), (0.15, 2.0), (0.2, 4.0)):
        assert driver.unit_action(v, omega, Limits(0.15, 4.0, False)) == tuple(unit_action(v, omega, 0.15, 4.0))
    assert driver.unit_action(-0.075, 0.0, Limits(0.15, 4.0, True)) == (-0.5, 0.0)


# --- selection ------------------------------------------------------------------------------
def test_segment_disk_intersection():
    q = (1.0, 0.0)
    assert segment_hits_disk(q, (0.5, 0.1), 0.1)
    assert not segment_hits_disk(q, (0.5, 0.11), 0.1)
    assert not segment_hits_disk(q, (1.2, 0.0), 0.1)  # beyond the end point
    assert segment_hits_disk((0.0, 0.0), (0.05, 0.0), 0.1)  # inside: always hindered


def test_clusters_merge_overlapping_influence_circles_only():
    r_robot, delta = 0.065, 0.04
    # two obstacles 0.2 m apart (influence circles 0.165 each overlap) and a far one
    b = _bodies([[0.0, 0.0], [0.2, 0.0], [2.0, 0.0]], [0.06, 0.06, 0.06])
    cluster_obstacles(b, r_robot, delta, 2)
    assert b["mask"].tolist() == [True, False, True]
    np.testing.assert_allclose([b[0].x, b[0].y], [0.1, 0.0])
    assert b[0].radius == pytest.approx(0.16)  # (0.2 + 0.06 + 0.06) / 2
    assert (b[2].x, b[2].y) == (2.0, 0.0)
    # a chain of three merges transitively and the circle encloses every member
    members = [[0.0, 0.0], [0.25, 0.1], [0.5, 0.0]]
    b = _bodies(members, [0.06, 0.06, 0.06], vel=[[0.03, 0.0], [0.0, 0.0], [0.0, 0.03]])
    cluster_obstacles(b, r_robot, delta, 2)
    assert b["mask"].tolist() == [True, False, False]  # in the slot of its lowest member
    for p in members:
        assert np.hypot(b[0].x - p[0], b[0].y - p[1]) + 0.06 <= b[0].radius + 1e-12
    assert (b[0].vx, b[0].vy) == pytest.approx((0.01, 0.01))  # the members' mean velocity
    # the corridor's spacing (0.4 m, r = 0.06) leaves room: no merge; robots never merge
    b = _bodies([[0.0, 0.0], [0.4, 0.0]], [0.06, 0.06])
    cluster_obstacles(b, r_robot, delta, 2)
    assert b["mask"].all()
    b = _bodies([[0.0, 0.0], [0.1, 0.0]], [0.065, 0.065], robot=[True, True])
    cluster_obstacles(b, r_robot, delta, 2)
    assert b["mask"].all()


def test_cluster_encloses_every_member_of_random_groups():
    """Random layouts: every observed obstacle ends inside a circle that is kept; robots keep
    their slots; a layout without overlapping influence circles is left as it was."""
    rng = np.random.default_rng(7)
    r_robot, delta, merged = 0.065, 0.04, 0
    for _ in range(300):
        m = rng.integers(1, 7)
        xy, radius = rng.uniform(-0.6, 0.6, (m, 2)), rng.uniform(0.03, 0.12, m)
        b = _bodies(xy, radius, robot=rng.random(m) < 0.2)
        b["mask"] = rng.random(m) < 0.85
        before = b.copy()
        cluster_obstacles(b, r_robot, delta, 3)
        static = before["mask"] & ~before["robot"]
        kept = b["mask"] & ~b["robot"]
        for j in np.flatnonzero(static):
            inside = np.hypot(b["x"] - xy[j, 0], b["y"] - xy[j, 1]) + radius[j] <= b["radius"] + 1e-12
            assert (inside & kept).any()
        for field in ("x", "y", "radius", "vx", "vy", "mask"):  # robots are never merged
            assert b[field][before["robot"]].tobytes() == before[field][before["robot"]].tobytes()
        gaps = np.hypot(*(xy[:, None] - xy[None]).T) - (radius[:, None] + radius[None] + 2 * (r_robot + delta))
        overlap = (gaps < 0) & static[:, None] & static[None] & ~np.eye(m, dtype=bool)
        if not overlap.any():
            for field in ("x", "y", "radius", "vx", "vy", "mask"):
                assert b[field].tobytes() == before[field].tobytes()
        merged += int(overlap.any())
        assert overlap.any() == bool((b["mask"] != before["mask"]).any())
    assert 0 < merged < 300


def test_shadow_target_moves_a_covered_node_to_the_rim():
    bodies = _bodies([[1.0, 0.0]], [0.06])
    candidates(bodies, 0.065, 0.04, 0.1, True)
    assert bodies[0].r_i == pytest.approx(0.165) and bodies[0].considered
    xy, inside = shadow_target((1.1, 0.0), bodies, 0.01)
    assert inside
    np.testing.assert_allclose(xy, [1.175, 0.0])
    xy, inside = shadow_target((1.3, 0.0), bodies, 0.01)
    assert not inside and xy == (1.3, 0.0)


def test_hindering_and_the_closest_one():
    bodies = _bodies([[1.0, 0.0], [0.4, 0.0], [0.5, 1.0]], [0.06, 0.06, 0.06])
    candidates(bodies, 0.065, 0.04, 0.1, True)
    assert closest_hindering((1.5, 0.0), bodies, -1, 0.0, True) == 1  # both on the way: the closer one
    assert closest_hindering((1.5, 0.0), bodies, 0, 0.7, True) == 0  # the avoided one stays within the margin
    assert closest_hindering((0.0, 1.0), bodies, -1, 0.0, True) == -1  # nothing between the robot and (0, 1)
    # robots count only within R_I + robot_range, and not at all without avoid_robots
    robots = _bodies([[0.6, 0.0], [0.25, 0.0]], [0.065, 0.065], robot=[True, True])
    candidates(robots, 0.065, 0.04, 0.1, True)
    assert robots["considered"].tolist() == [False, True] and closest_hindering((1.0, 0.0), robots, -1, 0.0, True) == 1
    # inside a robot's circle, that robot behind us (heading +x) does not hinder us: it gives way
    ahead, behind = _bodies([[0.1, 0.05]], [0.065], robot=[True]), _bodies([[-0.1, 0.05]], [0.065], robot=[True])
    for bodies in ahead, behind:
        candidates(bodies, 0.065, 0.04, 0.1, True)
    assert closest_hindering((-1.0, 0.0), ahead, -1, 0.0, True) == 0
    assert closest_hindering((1.0, 0.0), behind, -1, 0.0, True) == -1
    assert closest_hindering((1.0, 0.0), behind, -1, 0.0, False) == 0
    candidates(robots, 0.065, 0.04, 0.1, False)
    assert not robots["considered"].any()


def test_match_body_follows_identity_not_slot():
    bodies = _bodies([[0.5, 0.0], [0.3, 0.2]], [0.06, 0.06])
    candidates(bodies, 0.065, 0.04, 0.1, True)
    assert match_body((0.31, 0.19), False, bodies, 0.03) == 1
    assert match_body((0.0, 1.0), False, bodies, 0.03) == -1
    assert match_body((0.31, 0.19), True, bodies, 0.03) == -1  # not the same kind


def _past(**kw):
    """A `driver.Past` of a robot that has just appeared, with the given fields changed."""
    fresh = dict(avoiding=False, body_xy=(0.0, 0.0), body_is_robot=False, s=0, repulsive=False,
                 hold_until=-math.inf, time=0.0, theta_s=0.0, node_index=-1.0, node_xy=(0.0, 0.0), shadowed=False)
    return Past(**{**fresh, **kw})


def _select(target, bodies, past=None, **kw):
    g = Gains.from_params(ReferenceParams(**kw))
    return select(tuple(map(float, target)), True, 0.065, bodies, -1, past or _past(), g)


def test_selection_hierarchy_and_algorithm2_direction():
    # obstacle on the way -> avoidance of it, attractive phase, CW since the robot is "above"
    bodies = [[0.5, -0.02], [0.5, 1.0]]
    sel = _select([1.0, 0.0], _bodies(bodies, [0.06, 0.06]))
    assert sel.avoiding and sel.body == 0 and sel.s == 1 and not sel.repulsive and sel.switched
    assert sel.r_i == pytest.approx(0.165) and sel.r_c == pytest.approx(0.155) and sel.body_xy == (0.5, -0.02)
    # nothing on the way -> attraction
    sel = _select([0.0, -1.0], _bodies(bodies, [0.06, 0.06]))
    assert not sel.avoiding and sel.body == -1 and sel.s == 0 and sel.r_c == 0.0 and not sel.switched
    # the closest of two hindering obstacles wins
    assert _select([1.5, 0.0], _bodies([[1.0, 0.0], [0.4, 0.0]], [0.06, 0.06])).body == 1
    # Algorithm 2's direction every period, whatever the previous one was (0.3.0: no latch)
    past = _past(avoiding=True, body_xy=(0.5, 0.02), s=-1)
    assert _select([1.0, 0.0], _bodies([[0.5, 0.02]], [0.06])).s == -1  # geometry alone: below -> CCW
    same = _select([1.0, 0.0], _bodies([[0.5, 0.0]], [0.06]), past)
    assert same.s == 1 and not same.switched  # 2 cm off: the same body, found again by its position
    behind = _past(avoiding=True, body_xy=(0.05, -0.16), s=-1)
    assert _select([1.0, 0.0], _bodies([[0.05, -0.16]], [0.06]), behind).s == 1
    # robots count only within R_I + robot_range
    assert not _select([1.0, 0.0], _bodies([[0.6, 0.0]], [0.065], robot=[True])).avoiding
    sel = _select([1.0, 0.0], _bodies([[0.25, 0.0]], [0.065], robot=[True]))
    assert sel.avoiding and sel.body_is_robot


def test_selection_shadows_a_node_inside_an_influence_circle():
    sel = _select([1.1, 0.0], _bodies([[1.0, 0.0]], [0.06]))
    assert sel.shadowed and sel.target == pytest.approx((1.175, 0.0))  # O + (R_I + xi) toward the node
    assert sel.avoiding  # the circle lies between the robot and the shadow point
    assert not _select([1.1, 0.0], _bodies([[1.0, 0.0]], [0.06]), shadow_target=False).shadowed


def test_chatter_guard_holds_the_obstacle_after_repeated_switches():
    params = ReferenceParams()
    times = np.array([1.0, 0.9, 0.8, 0.7, -np.inf])
    # the 5th switch within 0.5 s: more than chatter_switches = 4 within the window
    hold_until = record_switch(times, 1.2, params.chatter_window, params.chatter_hold, -np.inf)
    assert hold_until == pytest.approx(1.2 + params.chatter_hold) and times.tolist() == [1.2, 1.0, 0.9, 0.8, 0.7]
    sparse = np.array([1.0, -np.inf, -np.inf, -np.inf, -np.inf])
    assert record_switch(sparse, 1.2, params.chatter_window, params.chatter_hold, -np.inf) == -np.inf
    bodies = _bodies([[0.3, 0.0]], [0.06])
    held = _past(avoiding=True, body_xy=(0.3, 0.0), s=1, time=1.2, hold_until=hold_until)
    clear = _select([0.0, 1.0], bodies, held)  # the target no longer needs avoidance, but the hold keeps it
    assert clear.avoiding and clear.held and not clear.switched
    assert not _select([0.0, 1.0], bodies, held, chatter_switches=0).avoiding
    assert not _select([0.0, 1.0], bodies, held._replace(time=3.5)).avoiding  # the hold has ended


def test_params_validate():
    with pytest.raises(ValueError, match="xi"):
        ReferenceParams(xi=0.05, delta=0.04)
    with pytest.raises(ValueError, match="sigma"):
        ReferenceParams(sigma=0.0)
    g = Gains.from_params(ReferenceParams.literal())
    assert g.compensation == limit_cycle.OFF and not (g.shadow or g.clusters or g.chatter_guard
                                                       or g.turn_before_go or g.ignore_behind or g.normalized)
    assert g.barrier == g.approach_gain == g.switch_margin == 0.0 and g.robot_range == math.inf
    assert Gains.from_params(ReferenceParams(robot_compensation="none")).compensation == limit_cycle.NONE


# --- the source itself -----------------------------------------------------------------------
def test_every_function_is_compiled():
    """A function that lost its decorator would still give the right numbers, only slowly; the
    Python side is the policy class, the NamedTuples' constructors and the cache guard."""
    import numba

    for module in MODULES:
        for name, fn in vars(module).items():
            if inspect.isfunction(fn) and fn.__module__ == module.__name__:
                pytest.fail(f"not compiled: {module.__name__}.{name}")
    assert isinstance(driver.act, numba.core.registry.CPUDispatcher)


def test_functions_are_short_and_take_few_arguments():
    """Readable as the specification: no function longer than 80 lines or with more than 12
    parameters; kernel arguments travel in named tuples."""
    for module in MODULES:
        for node in ast.walk(ast.parse(Path(inspect.getfile(module)).read_text())):
            if isinstance(node, ast.FunctionDef):
                lines = node.end_lineno - node.lineno + 1
                count = len(node.args.args) + len(node.args.kwonlyargs)
                assert lines <= 80 and count <= 12, (module.__name__, node.name, lines, count)


def test_narrow_passages_keep_the_middle_of_a_gap_free():
    """Two obstacles 20 cm apart (surface): their R_I circles (Delta = 4 cm) would overlap and read
    as a wall; narrowed, they touch in the middle of the gap, and the 13 cm robot fits."""
    bodies = _bodies([[0.5, 0.15], [0.5, -0.15]], [0.05, 0.05])
    candidates(bodies, 0.065, 0.04, 0.1, True)
    assert bodies["r_i"].tolist() == pytest.approx([0.155, 0.155])  # 0.31 > 0.30 apart: they overlap
    narrow_passages(bodies, 0.065, 0.04)
    assert bodies["r_i"].tolist() == pytest.approx([0.15, 0.15])  # touching at the gap's middle
    assert bodies['r_i'].sum() == pytest.approx(0.30)  # their sum: the centre distance, no overlap
    far = _bodies([[0.5, 0.3], [0.5, -0.3]], [0.05, 0.05])
    candidates(far, 0.065, 0.04, 0.1, True)
    narrow_passages(far, 0.065, 0.04)
    assert far["r_i"].tolist() == pytest.approx([0.155, 0.155])  # wide apart: untouched
    # a gap the robot cannot pass with pass_margin each side is one cluster instead
    tight = _bodies([[0.5, 0.12], [0.5, -0.12]], [0.05, 0.05])
    cluster_obstacles(tight, 0.065, 0.02, 2)
    assert tight["mask"].tolist() == [True, False]


def test_a_body_that_holds_the_robot_still_is_the_one_avoided():
    bodies = _bodies([[1.0, 0.0], [0.138, 0.0]], [0.06, 0.065], robot=[False, True])
    v, slot = barrier_speed(bodies, 0.065, 4.0, 0.005)
    assert slot == 1 and v < 0.01  # the robot 8 mm ahead sets the barrier
    target = (2.0, 0.3)
    g = Gains.from_params(ReferenceParams())
    sel = select(target, True, 0.065, bodies.copy(), 1, _past(), g)
    assert sel.avoiding and sel.body == 1 and sel.body_is_robot
    assert select(target, False, 0.065, bodies.copy(), 1, _past(), g).body == -1  # no node: nothing to avoid
