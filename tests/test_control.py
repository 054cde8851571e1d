"""Pure-math tests of formation_env.control (no environment): the paper's equations and our rules."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_env.control import (
    Bodies,
    Memory,
    ReferenceParams,
    attraction_setpoint,
    avoidance_direction,
    clearance_speed,
    cluster_obstacles,
    compensated_setpoint,
    cycle_field,
    cycle_radius,
    cycle_setpoint,
    heading_error,
    influence_radius,
    line_of_sight,
    linear_speed,
    lyapunov,
    match_body,
    obstacle_frame,
    saturate,
    segment_hits_disk,
    select,
    setpoint_angle,
    setpoint_rate,
    shadow_target,
    turn_rate,
)
from formation_env.policies import unit_action
from formation_env.world import integrate_unicycle, wrap_angle

angles = st.floats(-np.pi, np.pi)


# --- attraction, eqs. (4)-(16) --------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(x=st.floats(-2, 2), y=st.floats(-2, 2), theta_t=angles, v_t=st.floats(0.0, 0.1), extra=st.floats(0.005, 0.1))
def test_eq12_keeps_line_of_sight_constant_for_a_straight_target(x, y, theta_t, v_t, extra):
    """gamma_dot = 0 (eq. 11): robot on theta_S and target on its straight line keep gamma fixed."""
    e = np.array([x, y])
    if np.hypot(x, y) < 0.05:
        return
    v = v_t + extra  # b < 1 as eq. (20a) guarantees
    d0, gamma0 = line_of_sight(e)
    theta_s, unreachable = setpoint_angle(gamma0, theta_t, v_t / v)
    assert not unreachable
    # eq. (10) evaluated at the set-point
    gamma_dot = (v_t * np.sin(theta_t - gamma0) - v * np.sin(theta_s - gamma0)) / d0
    assert abs(gamma_dot) < 1e-9
    # and along the motion: both move straight for a time short of the meeting point
    t = 0.5 * d0 / (v + v_t)
    e_t = e + t * (v_t * np.array([np.cos(theta_t), np.sin(theta_t)]) - v * np.array([np.cos(theta_s), np.sin(theta_s)]))
    assert abs(wrap_angle(line_of_sight(e_t)[1] - gamma0)) < 1e-9


@given(gamma=angles, dev=st.floats(-np.pi / 2 + 1e-6, np.pi / 2 - 1e-6))
def test_eq15_setpoint_equals_target_heading_at_b1_for_an_escaping_target(gamma, dev):
    theta_t = gamma + dev  # |theta_T - gamma| < pi/2: escaping target
    theta_s, _ = setpoint_angle(gamma, theta_t, 1.0)
    assert abs(wrap_angle(theta_s - theta_t)) < 1e-9


@given(gamma=angles, dev=st.floats(np.pi / 2 + 1e-6, 3 * np.pi / 2 - 1e-6))
def test_eq16_mirrored_heading_for_an_approaching_target(gamma, dev):
    theta_t = gamma + dev
    theta_s, _ = setpoint_angle(gamma, theta_t, 1.0)
    assert abs(wrap_angle(theta_s - (np.pi - theta_t + 2 * gamma))) < 1e-9


def test_eq12_distance_decreases_for_both_target_cases():
    """eqs. (13)-(14): with b < 1 the set-point makes d_S_dot < 0, escaping or approaching."""
    rng = np.random.default_rng(0)
    e = rng.uniform(-1, 1, (1000, 2))
    theta_t = rng.uniform(-np.pi, np.pi, 1000)
    v_t, v = 0.04, 0.1
    theta_s, d_s, _, unreachable = attraction_setpoint(e, theta_t, v_t, v, 0.0)
    gamma = np.arctan2(e[:, 1], e[:, 0])
    d_dot = v_t * np.cos(gamma - theta_t) - v * np.cos(gamma - theta_s)  # eq. (6)
    assert not unreachable.any() and (d_dot < 0).all()


def test_unreachable_node_falls_back_to_pure_pursuit_and_freeze_near_the_node():
    # node faster than the robot, moving across the line of sight: eq. (12) has no solution
    theta_s, _, frozen, unreachable = attraction_setpoint(np.array([1.0, 0.0]), np.pi / 2, 0.2, 0.1, 0.005)
    assert unreachable and not frozen and theta_s == 0.0
    theta_s, d_s, frozen, unreachable = attraction_setpoint(np.array([0.001, 0.002]), 0.7, 0.04, 0.05, 0.005)
    assert frozen and not unreachable and theta_s == 0.7
    theta_s, *_ = attraction_setpoint(np.array([0.001, 0.0]), 0.7, 0.0, 0.0, 0.005, theta_robot=-0.2)
    assert theta_s == -0.2  # node at rest: keep the own heading


# --- limit cycles, eqs. (17)-(19), Algorithm 2 ------------------------------------------------
def _follow_field(p0, s, r_c, normalized, mu=1.0, speed=0.1, dt=0.005, steps=8000):
    """Integrate p_dot = speed f/|f| (RK4) and return the trajectory (steps+1, 2)."""
    def vel(p):
        f = cycle_field(p, s, r_c, mu, normalized)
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
@pytest.mark.parametrize("s", [1, -1])
@pytest.mark.parametrize("start", [0.3, 2.0])
def test_limit_cycle_converges_to_rc_in_the_chosen_direction(normalized, s, start):
    r_c = 0.16
    # In metres the radial term (R_c^2 - r^2 ~ 0.02 m^2) is weak against the rotation: the orbit
    # is reached after tens of metres of path (the unit pitfall of paper_spec section 6).
    steps, dt = (8000, 0.005) if normalized else (30000, 0.02)
    traj = _follow_field([start * r_c, 0.0], s, r_c, normalized, dt=dt, steps=steps)
    r = np.linalg.norm(traj, axis=-1)
    assert abs(r[-1] - r_c) < 1e-3
    turn = np.unwrap(np.arctan2(traj[:, 1], traj[:, 0]))
    last = np.diff(turn[-500:])
    assert (np.sign(last) == -s).all()  # CW (s = +1): polar angle decreases


def test_normalized_form_is_eq17_in_units_of_rc():
    rel, r_c = np.array([0.05, -0.12]), 0.16
    f_m = cycle_field(rel / r_c, 1, 1.0, 1.0, normalized=False)  # metres form with R_c = 1
    f_n = cycle_field(rel, 1, r_c, 1.0, normalized=True)
    np.testing.assert_allclose(f_m, f_n, rtol=1e-12)
    x, y = rel
    np.testing.assert_allclose(cycle_field(rel, -1, r_c, 1.0, False),
                               [-y + x * (r_c**2 - x * x - y * y), x + y * (r_c**2 - x * x - y * y)])  # eq. (18)
    assert cycle_setpoint(rel, 1, r_c) == pytest.approx(np.arctan2(f_n[1], f_n[0]))


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-0.4, 0.4), y=st.floats(-0.4, 0.4), s=st.sampled_from([1, -1]), normalized=st.booleans(),
       heading=angles, v=st.floats(0.01, 0.15), vox=st.floats(-0.05, 0.05), voy=st.floats(-0.05, 0.05),
       mu=st.floats(0.5, 2.0))
def test_analytic_setpoint_rate_matches_finite_difference(x, y, s, normalized, heading, v, vox, voy, mu):
    rel = np.array([x, y])
    if np.hypot(x, y) < 0.02:
        return
    r_c, v_obs = 0.16, np.array([vox, voy])
    rel_vel = v * np.array([np.cos(heading), np.sin(heading)]) - v_obs
    theta, omega_s, speed = compensated_setpoint(rel, rel_vel, s, r_c, v, v_obs, mu, normalized)
    if speed < 0.02:  # u nearly cancels: the angle is ill-conditioned
        return
    h = 1e-6
    plus = compensated_setpoint(rel + h * rel_vel, rel_vel, s, r_c, v, v_obs, mu, normalized)[0]
    minus = compensated_setpoint(rel - h * rel_vel, rel_vel, s, r_c, v, v_obs, mu, normalized)[0]
    fd = wrap_angle(plus - minus) / (2 * h)
    assert abs(omega_s - fd) < 1e-4 * max(1.0, abs(fd))


def test_static_obstacle_compensation_is_eq19():
    rel = np.array([[0.1, 0.05], [-0.2, 0.3]])
    theta, _, speed = compensated_setpoint(rel, np.zeros_like(rel), 1, 0.16, 0.1, np.zeros_like(rel))
    np.testing.assert_allclose(theta, cycle_setpoint(rel, 1, 0.16))
    np.testing.assert_allclose(speed, 0.1)


def test_algorithm2_direction_and_phase():
    obstacle, target = np.array([0.0, 0.0]), np.array([1.0, 0.0])
    above_behind = np.array([-0.2, 0.05])
    x_o, y_o = obstacle_frame(above_behind - obstacle, target - obstacle)
    assert x_o < 0 < y_o and avoidance_direction(y_o) == 1  # over the top, clockwise
    r_c, repulsive = cycle_radius(0.2, x_o, 0.01)
    assert r_c == pytest.approx(0.19) and not repulsive  # attractive phase R_I - xi
    x_o, y_o = obstacle_frame(np.array([0.1, -0.2]), target - obstacle)
    assert avoidance_direction(y_o) == -1
    r_c, repulsive = cycle_radius(0.2, x_o, 0.01)
    assert r_c == pytest.approx(0.21) and repulsive  # escape: R_I + xi
    # the frame turns with the target: a target straight above makes "above" the x axis
    x_o, y_o = obstacle_frame(np.array([0.1, 0.0]), np.array([0.0, 1.0]))
    assert x_o == pytest.approx(0.0) and y_o == pytest.approx(-0.1)
    assert influence_radius(0.06, 0.065, 0.04) == pytest.approx(0.165)


# --- control law, eqs. (20)-(23) -------------------------------------------------------------
def test_eq20a_speed_blends_from_vmax_to_vt():
    assert linear_speed(10.0, 0.042, 0.15, 0.15) == pytest.approx(0.15)
    assert linear_speed(0.0, 0.042, 0.15, 0.15) == pytest.approx(0.042)
    assert linear_speed(0.15, 0.042, 0.15, 0.15) == pytest.approx(0.15 - 0.108 / np.e)


def test_lyapunov_decreases_under_the_unsaturated_law_limit_cycle():
    """V = theta~^2/2 (eq. 23) decreases along a closed loop on the limit cycle with the analytic
    omega_S, the robot integrated exactly, omega never saturating."""
    r_c, v, k1, dt = 0.16, 0.1, 2.0, 0.01
    pose = np.array([-0.3, 0.1, 1.2])  # obstacle at the origin, heading far from the set-point
    values = []
    for _ in range(600):
        rel = pose[:2]
        rel_vel = v * np.array([np.cos(pose[2]), np.sin(pose[2])])
        theta_s, omega_s, _ = compensated_setpoint(rel, rel_vel, 1, r_c, v, np.zeros(2))
        theta_tilde = heading_error(theta_s, pose[2])
        values.append(lyapunov(theta_tilde))
        omega = turn_rate(omega_s, theta_tilde, k1)
        assert abs(omega) < 4.0
        pose = integrate_unicycle(pose, v, omega, dt)
    values = np.array(values)
    assert (np.diff(values) <= 1e-9).all() and values[-1] < 1e-4 * values[0]


def test_lyapunov_decreases_under_the_unsaturated_law_attraction():
    """The same for attraction to a node on a straight line, omega_S by finite difference."""
    v_t, theta_t, dt, k1 = 0.042, 0.3, 0.05, 2.0
    node = np.array([0.8, 0.4])
    pose = np.array([0.0, 0.0, -0.5])
    theta_prev, omega_prev, values = None, 0.0, []
    for _ in range(200):
        e = node - pose[:2]
        d, _ = line_of_sight(e)
        v = linear_speed(d, v_t, 0.15, 0.15)
        theta_s, _, _, _ = attraction_setpoint(e, theta_t, v_t, v, 0.0)
        local = heading_error(theta_s, pose[2])  # set-point in the robot frame
        omega_s = 0.0 if theta_prev is None else setpoint_rate(local, theta_prev, omega_prev * dt, dt)
        values.append(lyapunov(local))
        omega = turn_rate(omega_s, local, k1)
        assert abs(omega) < 4.0
        pose = integrate_unicycle(pose, v, omega, dt)
        node = node + v_t * dt * np.array([np.cos(theta_t), np.sin(theta_t)])
        theta_prev, omega_prev = local, omega
    values = np.array(values)
    # the finite difference lags one period: V shrinks by at least (1 - k1 dt)^2 ~ 0.81 per step
    # up to an O(dt^2) residue, far below the initial value
    assert (values[1:] <= values[:-1] * 0.85 + 1e-6).all() and values[-1] < 1e-6


@settings(max_examples=300)
@given(a=angles, step=st.floats(-0.2, 0.2), own=st.floats(-0.2, 0.2))
def test_wrap_around_never_gives_a_2pi_jump_in_omega(a, step, own):
    dt = 0.05
    before = a
    after = wrap_angle(a + step - own)  # what the robot frame shows after turning by `own`
    rate = setpoint_rate(after, before, own, dt)
    assert rate == pytest.approx(step / dt, abs=1e-6)
    # the heading error of a set-point just across +-pi is small, not ~2 pi
    assert abs(heading_error(np.pi - 0.01, -np.pi + 0.01)) == pytest.approx(0.02)
    assert abs(turn_rate(0.0, heading_error(wrap_angle(a + step), a), 2.0)) <= 2.0 * 0.2 + 1e-9


def test_saturation_keeps_omega_and_scales_v_to_the_wheels():
    v, omega = saturate(np.array([0.3, 0.1]), np.array([6.0, -1.0]), 4.0, 0.4, 0.1)
    np.testing.assert_allclose(omega, [4.0, -1.0])
    np.testing.assert_allclose(v, [0.2, 0.1])  # 0.4 - 4 * 0.05 = 0.2: |v +- omega L/2| <= 0.4


def test_speed_barrier_limits_only_the_approach():
    v = np.array([0.15, 0.15, 0.15])
    cos = np.array([[1.0], [0.0], [-1.0]])  # head-on, beside, behind
    out = clearance_speed(v, cos, np.full((3, 1), 0.01), 4.0)
    np.testing.assert_allclose(out, [0.04, 0.15, 0.15])
    assert clearance_speed(v, cos, np.full((3, 1), 0.01), 0.0) is v


def test_unit_action_inverts_the_env_scaling():
    a = unit_action(np.array([0.0, 0.075, 0.15, 0.2]), np.array([-5.0, 0.0, 2.0, 4.0]), 0.15, 4.0)
    np.testing.assert_allclose(a, [[-1, -1], [0, 0], [1, 0.5], [1, 1]])
    np.testing.assert_allclose(unit_action(np.array([-0.075]), np.array([0.0]), 0.15, 4.0, True), [[-0.5, 0]])


# --- selection ------------------------------------------------------------------------------
def test_segment_disk_intersection():
    p, q = np.zeros(2), np.array([1.0, 0.0])
    assert segment_hits_disk(p, q, np.array([0.5, 0.1]), 0.1)
    assert not segment_hits_disk(p, q, np.array([0.5, 0.11]), 0.1)
    assert not segment_hits_disk(p, q, np.array([1.2, 0.0]), 0.1)  # beyond the end point
    assert segment_hits_disk(p, p, np.array([0.05, 0.0]), 0.1)  # inside: always hindered


def _bodies(xy, radius, is_robot=None, vel=None):
    xy = np.asarray(xy, float)[None, None]
    m = xy.shape[2]
    return Bodies(xy=xy, radius=np.asarray(radius, float)[None, None],
                  vel=np.zeros_like(xy) if vel is None else np.asarray(vel, float)[None, None],
                  mask=np.ones((1, 1, m), bool),
                  is_robot=np.zeros((1, 1, m), bool) if is_robot is None else np.asarray(is_robot)[None, None])


def test_clusters_merge_overlapping_influence_circles_only():
    r_robot, delta = np.array([[0.065]]), 0.04
    # two obstacles 0.2 m apart (influence circles 0.165 each overlap) and a far one
    b = cluster_obstacles(_bodies([[0.0, 0.0], [0.2, 0.0], [2.0, 0.0]], [0.06, 0.06, 0.06]), r_robot, delta)
    assert b.mask[0, 0].tolist() == [True, False, True]
    np.testing.assert_allclose(b.xy[0, 0, 0], [0.1, 0.0])
    assert b.radius[0, 0, 0] == pytest.approx(0.16)  # (0.2 + 0.06 + 0.06) / 2
    np.testing.assert_allclose(b.xy[0, 0, 2], [2.0, 0.0])
    # a chain of three merges transitively and the circle encloses every member
    b = cluster_obstacles(_bodies([[0.0, 0.0], [0.25, 0.1], [0.5, 0.0]], [0.06, 0.06, 0.06]), r_robot, delta)
    assert b.mask[0, 0].sum() == 1
    centre, radius = b.xy[0, 0, 0], b.radius[0, 0, 0]
    for p in ([0.0, 0.0], [0.25, 0.1], [0.5, 0.0]):
        assert np.linalg.norm(centre - p) + 0.06 <= radius + 1e-12
    # the corridor's spacing (0.4 m, r = 0.06) leaves room: no merge; robots never merge
    b = cluster_obstacles(_bodies([[0.0, 0.0], [0.4, 0.0]], [0.06, 0.06]), r_robot, delta)
    assert b.mask.all()
    b = cluster_obstacles(_bodies([[0.0, 0.0], [0.1, 0.0]], [0.065, 0.065], is_robot=[True, True]), r_robot, delta)
    assert b.mask.all()


def test_clustering_a_batch_equals_clustering_each_row_alone():
    # Only rows with overlapping circles are worked on; the others must come out untouched and
    # every row exactly as if it were clustered on its own.
    rng = np.random.default_rng(7)
    b, n, m = 6, 3, 5
    xy = rng.uniform(-0.6, 0.6, (b, n, m, 2))
    xy[0, 0, 1] = xy[0, 0, 0]  # coincident members
    bodies = Bodies(xy=xy, radius=rng.uniform(0.03, 0.12, (b, n, m)), vel=rng.normal(0, 0.05, (b, n, m, 2)),
                    mask=rng.random((b, n, m)) < 0.8, is_robot=np.broadcast_to(np.arange(m) >= 4, (b, n, m)))
    r_robot = rng.uniform(0.05, 0.08, (b, n))
    whole = cluster_obstacles(bodies, r_robot, 0.04)
    merged = 0
    for w in range(b):
        for i in range(n):
            one = cluster_obstacles(Bodies(*(f[w:w + 1, i:i + 1] for f in bodies)), r_robot[w:w + 1, i:i + 1], 0.04)
            for got, alone in zip(whole, one):
                np.testing.assert_array_equal(got[w, i], alone[0, 0])
            merged += int(not np.array_equal(one.mask[0, 0], bodies.mask[w, i]))
    assert 0 < merged < b * n  # the case mixes rows that merge and rows that do not


def test_shadow_target_moves_a_covered_node_to_the_rim():
    bodies = _bodies([[1.0, 0.0]], [0.06])
    r_i = np.array([[[0.165]]])
    xy, inside = shadow_target(np.array([[[1.1, 0.0]]]), bodies, r_i, 0.01)
    assert inside[0, 0]
    np.testing.assert_allclose(xy[0, 0], [1.175, 0.0])
    xy, inside = shadow_target(np.array([[[1.3, 0.0]]]), bodies, r_i, 0.01)
    assert not inside[0, 0] and xy[0, 0, 0] == 1.3


def test_match_body_follows_identity_not_slot():
    bodies = _bodies([[0.5, 0.0], [0.3, 0.2]], [0.06, 0.06])
    k = match_body(np.array([[[0.31, 0.19]]]).reshape(1, 1, 2), np.zeros((1, 1), bool), np.ones((1, 1), bool), bodies, 0.03)
    assert k[0, 0] == 1
    k = match_body(np.array([[0.0, 1.0]]).reshape(1, 1, 2), np.zeros((1, 1), bool), np.ones((1, 1), bool), bodies, 0.03)
    assert k[0, 0] == -1


def _select(target, bodies, memory=None, **kw):
    params = ReferenceParams(**kw)
    memory = memory or Memory.fresh((1, 1), params.chatter_switches + 1)
    return select(np.asarray(target, float).reshape(1, 1, 2), np.ones((1, 1), bool), bodies,
                  np.full((1, 1), 0.065), memory, params)


def test_selection_hierarchy_and_latching():
    # obstacle on the way -> avoidance of it, attractive phase, CW since the robot is "above"
    bodies = _bodies([[0.5, -0.02], [0.5, 1.0]], [0.06, 0.06])
    sel = _select([1.0, 0.0], bodies)
    assert sel.avoiding[0, 0] and sel.body[0, 0] == 0 and sel.s[0, 0] == 1 and not sel.repulsive[0, 0]
    # nothing on the way -> attraction
    sel = _select([0.0, -1.0], bodies)
    assert not sel.avoiding[0, 0] and sel.body[0, 0] == -1 and sel.s[0, 0] == 0
    # the closest of two hindering obstacles wins
    sel = _select([1.5, 0.0], _bodies([[1.0, 0.0], [0.4, 0.0]], [0.06, 0.06]))
    assert sel.body[0, 0] == 1
    # a latched direction survives the geometry flipping to the other side
    memory = Memory.fresh((1, 1), 5)._replace(avoiding=np.ones((1, 1), bool), body_xy=np.array([[[0.5, 0.02]]]),
                                              r_i=np.full((1, 1), 0.165), s=np.full((1, 1), -1))
    flipped = _bodies([[0.5, 0.02]], [0.06])
    assert _select([1.0, 0.0], flipped).s[0, 0] == -1  # geometry alone: below -> CCW
    assert _select([1.0, 0.0], _bodies([[0.5, -0.02]], [0.06]), memory).s[0, 0] == -1
    assert _select([1.0, 0.0], _bodies([[0.5, -0.02]], [0.06]), memory, paper_strict=True).s[0, 0] == 1
    # robots count only within R_I + robot_range
    far_robot = _bodies([[0.6, 0.0]], [0.065], is_robot=[True])
    assert not _select([1.0, 0.0], far_robot).avoiding[0, 0]
    assert _select([1.0, 0.0], _bodies([[0.25, 0.0]], [0.065], is_robot=[True])).avoiding[0, 0]


def test_chatter_guard_holds_the_obstacle_after_repeated_switches():
    bodies = _bodies([[0.3, 0.0]], [0.06])
    params = ReferenceParams()
    times = np.array([[[1.0, 0.9, 0.8, 0.7, -np.inf]]])
    memory = Memory.fresh((1, 1), 5)._replace(switch_times=times, time=np.full((1, 1), 1.2))
    sel = _select([1.0, 0.0], bodies, memory)  # attraction -> avoidance: the 5th switch in 0.5 s
    assert sel.switched[0, 0] and sel.hold_until[0, 0] == pytest.approx(1.2 + params.chatter_hold)
    held = memory._replace(avoiding=np.ones((1, 1), bool), body_xy=np.array([[[0.3, 0.0]]]), s=np.ones((1, 1), int),
                           r_i=np.full((1, 1), 0.165), hold_until=sel.hold_until)
    clear = _select([0.0, 1.0], bodies, held)  # the target no longer needs avoidance, but the hold keeps it
    assert clear.avoiding[0, 0] and clear.held[0, 0]


def test_params_validate():
    with pytest.raises(ValueError, match="xi"):
        ReferenceParams(xi=0.05, delta=0.04)
    with pytest.raises(ValueError, match="sigma"):
        ReferenceParams(sigma=0.0)
    strict = ReferenceParams(paper_strict=True)
    assert not (strict.use_shadow_target or strict.use_latch or strict.use_clusters or strict.use_chatter_guard
                or strict.use_turn_before_go or strict.use_velocity_compensation) and strict.barrier == 0.0
