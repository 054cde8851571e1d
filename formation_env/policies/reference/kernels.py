"""Kernels of the reference controller (policies/reference.py with control/), operation for
operation, one robot slot at a time.

The controller's transcendental functions other than sin and cos (exp in eq. 20a, arcsin in
eq. 12, the atan2s of the line of sight and of the limit-cycle field) come from numpy, as for the
engine's kernels, so one period is three kernels with numpy in between:

    numpy   node heading = atan2(node_sin, node_cos)
    select  memory into the new frame, clusters, shadow target, hindering body, chatter guard,
            direction and phase (control/selection.py); the exponents of eq. (20a)
    numpy   exp of the two exponents, line-of-sight angle gamma = atan2(target)
    fields  the speeds of eq. (20a), the argument of eq. (12)'s arcsin, the limit-cycle
            velocity u whose direction is eq. (19)'s set-point
    numpy   arcsin, atan2(u)
    law     set-points and their rates, speed barrier, restarts, eqs. (20)-(23), saturation,
            unit actions, the next memory and the diagnostics

Arrays travel as tuples: the memory in the order of `policies.reference.MEMORY`, the rest in
the order of `WORK` and `DIAGNOSTICS`.
Gains are a `Gains` tuple; compensation modes: 0 off, 1 approach, 2 full, 3 none (robots get none).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ._numba import jit
from .world import _wrap


_F, _B, _I = np.float64, np.bool_, np.int64
# What the kernels hand each other, per robot slot (B, N): name, dtype, trailing shape. select
# fills up to x_av, numpy theta_t to e_av, fields up to v_obs, numpy the rest.
WORK = (("fresh", _B, ()), ("has", _B, ()), ("node_switch", _B, ()), ("body", _I, ()), ("held", _B, ()),
        ("switched", _B, ()), ("r_c", _F, ()), ("v_t", _F, ()), ("target", _F, (2,)), ("x_att", _F, ()),
        ("x_av", _F, ()), ("theta_t", _F, ()), ("gamma", _F, ()), ("e_att", _F, ()), ("e_av", _F, ()),
        ("v_att", _F, ()), ("v_field", _F, ()), ("d_s", _F, ()), ("unreachable", _B, ()), ("asin_arg", _F, ()),
        ("u", _F, (2,)), ("speed", _F, ()), ("v_obs", _F, (2,)), ("asin", _F, ()), ("theta_u", _F, ()))
# ReferencePolicy.diagnostics_batch, in its order
DIAGNOSTICS = (("mode", _I, ()), ("obstacle", _I, ()), ("obstacle_is_robot", _B, ()), ("obstacle_xy", _F, (2,)),
               ("direction", _I, ()), ("phase", _I, ()), ("setpoint", _F, ()), ("lyapunov", _F, ()),
               ("omega_s", _F, ()), ("v", _F, ()), ("omega", _F, ()), ("shadowed", _B, ()), ("held", _B, ()),
               ("unreachable", _B, ()))


def arrays(spec, b, n):
    """{name: uninitialized array (b, n, *tail)} for a spec such as WORK, in its order."""
    return {name: np.empty((b, n) + tail, dtype) for name, dtype, tail in spec}


class Gains(NamedTuple):
    """ReferenceParams as plain numbers, effective switches resolved (`from_params`)."""

    dt: float
    v_max: float
    sigma2: float
    k1: float
    delta: float
    xi: float
    mu: float
    eps_d: float
    omega_max: float
    v_wheel_max: float
    wheel_base: float
    normalized: bool
    speed_to_obstacle: bool
    avoid_robots: bool
    robot_range: float
    compensation: int
    shadow: bool
    latch: bool
    keep_range: float
    clusters: bool
    passes: int
    chatter_guard: bool
    window: float
    hold: float
    turn_before_go: bool
    barrier: float
    barrier_margin: float
    match_tolerance: float
    node_jump: float

    @classmethod
    def from_params(cls, p):
        """Gains of a ReferenceParams p."""
        mode = (1 + ("approach", "full", "none").index(p.robot_compensation)) if p.use_velocity_compensation else 0
        return cls(float(p.dt), float(p.v_max), float(p.sigma**2), float(p.k1), float(p.delta), float(p.xi),
                   float(p.mu), float(p.eps_d), float(p.omega_max), float(p.v_wheel_max), float(p.wheel_base),
                   bool(p.normalized_cycle), bool(p.speed_to_obstacle), bool(p.avoid_robots), float(p.robot_range),
                   mode, bool(p.use_shadow_target), bool(p.use_latch), float(p.keep_direction_range),
                   bool(p.use_clusters), int(p.cluster_passes), bool(p.use_chatter_guard), float(p.chatter_window),
                   float(p.chatter_hold), bool(p.use_turn_before_go), float(p.barrier), float(p.barrier_margin),
                   float(p.match_tolerance), float(p.node_jump))


# numpy's elementwise rules, signed zeros included: maximum/minimum return the second argument
# on a tie, clip returns x itself unless it lies strictly outside [lo, hi].
@jit
def _max(a, b):
    return a if a > b else b


@jit
def _min(a, b):
    return a if a < b else b


@jit
def _clip(x, lo, hi):
    return lo if x < lo else (hi if x > hi else x)


@jit
def _linked(ax, ay, ar, bx, by, br, r_robot, delta):
    """Whether the circles of influence (radius r + r_robot + delta, m) of two obstacles at
    (ax, ay) and (bx, by) with radii ar and br overlap."""
    dx, dy = bx - ax, by - ay
    bound = (ar + r_robot + delta) + (br + r_robot + delta)
    # sqrt(dx^2 + dy^2) >= |dx| (and |dy|) holds after rounding too
    return abs(dx) < bound and abs(dy) < bound and math.sqrt(dx * dx + dy * dy) < bound


@jit
def _cluster(cx, cy, rad, vx, vy, mask, k_o, r_robot, g, adj, reach, nx, ny, nrad, nvx, nvy, nmask):
    """control.selection._merge on the obstacle slots 0..k_o-1 of one robot, in place; the
    remaining arguments are scratch (k_o, k_o) and (k_o,)."""
    for _ in range(g.passes):
        hit = False
        for a in range(k_o):
            adj[a, a] = mask[a]
            for b in range(a + 1, k_o):  # symmetric: |O_a O_b| and R_I,a + R_I,b do not depend on the order
                link = mask[a] and mask[b] and _linked(cx[a], cy[a], rad[a], cx[b], cy[b], rad[b], r_robot, g.delta)
                adj[a, b] = adj[b, a] = link
                hit = hit or link
        if not hit:
            return
        reach[:, :] = adj
        for m in range(k_o):  # transitive closure: the same relation as numpy's repeated squaring
            for a in range(k_o):
                if reach[a, m]:
                    for b in range(k_o):
                        reach[a, b] = reach[a, b] or reach[m, b]
        for k in range(k_o):
            nx[k], ny[k], nrad[k], nvx[k], nvy[k], nmask[k] = cx[k], cy[k], rad[k], vx[k], vy[k], mask[k]
            count = 0
            rep = -1
            for j in range(k_o):
                if reach[k, j]:
                    count += 1
                    if rep < 0:
                        rep = j
            if not (mask[k] and count > 1):
                continue
            if rep < k:  # the members of a cluster share its rows of reach, so its circle too
                nx[k], ny[k], nrad[k], nvx[k], nvy[k], nmask[k] = nx[rep], ny[rep], nrad[rep], nvx[rep], nvy[rep], False
                continue
            best, pa, pb = -np.inf, 0, 0
            for a in range(k_o):
                for b in range(k_o):
                    if reach[k, a] and reach[k, b]:
                        dx, dy = cx[b] - cx[a], cy[b] - cy[a]
                        span = math.sqrt(dx * dx + dy * dy) + rad[a] + rad[b]
                        if span > best:
                            best, pa, pb = span, a, b
            dx, dy = cx[pb] - cx[pa], cy[pb] - cy[pa]
            d_ab = math.sqrt(dx * dx + dy * dy)
            ux, uy = (dx / d_ab, dy / d_ab) if d_ab > 0.0 else (0.0, 0.0)
            ox = 0.5 * ((cx[pa] - rad[pa] * ux) + (cx[pb] + rad[pb] * ux))
            oy = 0.5 * ((cy[pa] - rad[pa] * uy) + (cy[pb] + rad[pb] * uy))
            enclosing = -np.inf
            sx, sy = 0.0, 0.0
            for j in range(k_o):
                if reach[k, j]:
                    ex, ey = cx[j] - ox, cy[j] - oy
                    enclosing = _max(enclosing, math.sqrt(ex * ex + ey * ey) + rad[j])
                # the running sum of numpy's cumsum: its first term is the sum's start
                tx, ty = (vx[j], vy[j]) if reach[k, j] else (0.0, 0.0)
                sx, sy = (tx, ty) if j == 0 else (sx + tx, sy + ty)
            nx[k], ny[k], nrad[k] = ox, oy, enclosing
            nvx[k], nvy[k] = sx / count, sy / count
            nmask[k] = mask[k] and rep == k
        for k in range(k_o):
            cx[k], cy[k], rad[k], vx[k], vy[k], mask[k] = nx[k], ny[k], nrad[k], nvx[k], nvy[k], nmask[k]


@jit
def select(obs, heads, k_o, k_r, mem, out, work, g):
    """The memory update and set-point selection of one period for observations obs (B, N, D)
    (float32 or float64, read as float64) with k_o obstacle and k_r robot blocks; heads = column
    indices (speed, turn_rate, radius, progress, has_node, node_index, node_x, node_y, node_vx,
    node_vy, first obstacle block, first robot block). Reads mem, writes the selection's part of out (the next memory)
    and work."""
    (m_avoiding, m_body_xy, m_body_is_robot, m_r_i, m_s, m_switch_times, m_hold_until, m_time, m_body_vel,
     m_theta_s, m_repulsive, m_node_index, m_node_xy, m_node_vel, m_shadowed, m_frozen, m_present, m_progress) = mem
    (o_avoiding, o_body_xy, o_body_is_robot, o_r_i, o_s, o_switch_times, o_hold_until, o_time, o_body_vel,
     o_theta_s, o_repulsive, o_node_index, o_node_xy, o_node_vel, o_shadowed, o_frozen, o_present, o_progress) = out
    fresh, has, node_switch, body, held, switched, r_c, v_t, target, x_att, x_av = work[:11]
    c_v, c_w, c_rad, c_prog, c_has, c_idx, c_nx, c_ny, c_nvx, c_nvy, c_obst, c_rob = heads
    nb, n = obs.shape[:2]
    kk = k_o + k_r
    history = m_switch_times.shape[2]
    dt = g.dt
    cx, cy, rad, vx, vy = np.empty(kk), np.empty(kk), np.empty(kk), np.empty(kk), np.empty(kk)
    mask, ri, considered = np.empty(kk, np.bool_), np.empty(kk), np.empty(kk, np.bool_)
    adj, reach = np.empty((k_o, k_o), np.bool_), np.empty((k_o, k_o), np.bool_)
    nx, ny, nrad, nvx, nvy, nmask = (np.empty(k_o), np.empty(k_o), np.empty(k_o), np.empty(k_o), np.empty(k_o),
                                     np.empty(k_o, np.bool_))
    times = np.empty(history)
    ob = np.empty(obs.shape[2])
    for w in range(nb):
        progress = -np.inf
        for i in range(n):
            progress = _max(progress, obs[w, i, c_prog])
        o_progress[w] = progress
        restarted = progress < m_progress[w]
        for i in range(n):
            ob[:] = obs[w, i]  # float64, as numpy's path computes, whatever obs holds
            v, omega, r_robot = ob[c_v], ob[c_w], ob[c_rad]
            present = r_robot > 0.0
            new = present and (not m_present[w, i] or restarted)
            fresh[w, i] = new
            # the memory of a robot that has just appeared is Memory.fresh / ReferencePolicy._fresh
            was_avoiding = m_avoiding[w, i] and not new
            was_robot = m_body_is_robot[w, i] and not new
            was_r_i = 0.0 if new else m_r_i[w, i]
            was_s = 0 if new else m_s[w, i]
            hold_until = -np.inf if new else m_hold_until[w, i]
            now = 0.0 if new else m_time[w, i]
            for c in range(history):
                times[c] = -np.inf if new else m_switch_times[w, i, c]
            bx, by = (0.0, 0.0) if new else (m_body_xy[w, i, 0], m_body_xy[w, i, 1])
            bvx, bvy = (0.0, 0.0) if new else (m_body_vel[w, i, 0], m_body_vel[w, i, 1])
            pnx, pny = (0.0, 0.0) if new else (m_node_xy[w, i, 0], m_node_xy[w, i, 1])
            pnvx, pnvy = (0.0, 0.0) if new else (m_node_vel[w, i, 0], m_node_vel[w, i, 1])
            p_index = -1.0 if new else m_node_index[w, i]

            # ego motion (policies.reference.ego_motion, into_new_frame)
            half = 0.5 * omega * dt
            zero = 1.0 if half == 0.0 else 0.0
            sin_half = np.sin(half)
            chord = v * dt * (sin_half / (half + zero) + zero)
            # numpy turns by heading = 0.0 + half, which differs from half only for -0.0, where
            # either sign gives the same shift
            shx, shy = 0.0 + chord * np.cos(half), 0.0 + chord * sin_half
            rot = omega * dt
            cr, sr = np.cos(rot), np.sin(rot)
            dx, dy = bx + bvx * dt - shx, by + bvy * dt - shy
            pbx, pby = cr * dx + sr * dy, -sr * dx + cr * dy
            dx, dy = pnx + pnvx * dt - shx, pny + pnvy * dt - shy
            ppx, ppy = cr * dx + sr * dy, -sr * dx + cr * dy

            has_node = ob[c_has] > 0.5 and present
            has[w, i] = has_node
            tx, ty = ob[c_nx], ob[c_ny]
            ex, ey = tx - ppx, ty - ppy
            node_switch[w, i] = ob[c_idx] != p_index or math.sqrt(ex * ex + ey * ey) > g.node_jump

            for j in range(kk):
                at = c_obst + 6 * j if j < k_o else c_rob + 6 * (j - k_o)
                mask[j] = ob[at] > 0.5
                cx[j], cy[j], rad[j], vx[j], vy[j] = ob[at + 1], ob[at + 2], ob[at + 3], ob[at + 4], ob[at + 5]
            # _cluster changes nothing unless two obstacles link, and a call costs more than this test
            linked = False
            for a in range(k_o if g.clusters else 0):
                for b in range(a + 1, k_o):
                    linked = linked or (mask[a] and mask[b]
                                        and _linked(cx[a], cy[a], rad[a], cx[b], cy[b], rad[b], r_robot, g.delta))
            if linked:
                _cluster(cx, cy, rad, vx, vy, mask, k_o, r_robot, g, adj, reach, nx, ny, nrad, nvx, nvy, nmask)
            # hypot(x, y) >= max(|x|, |y|) for any faithfully rounded hypot, so a body whose |x| or
            # |y| alone exceeds a bound is beyond it: such tests skip the hypot, with the same outcome.
            for j in range(kk):
                ri[j] = rad[j] + r_robot + g.delta
                considered[j] = mask[j]
                if j >= k_o and mask[j]:
                    bound = ri[j] + g.robot_range
                    considered[j] = (g.avoid_robots and abs(cx[j]) < bound and abs(cy[j]) < bound
                                     and math.hypot(cx[j], cy[j]) < bound)

            # shadow target: the deepest static circle of influence holding the node
            shadowed = False
            if g.shadow:
                deepest, kd = -np.inf, 0
                for j in range(k_o):
                    ox, oy = tx - cx[j], ty - cy[j]
                    # |dx| or |dy| >= R_I: depth <= 0, never the deepest positive one
                    if considered[j] and abs(ox) < ri[j] and abs(oy) < ri[j]:
                        depth = ri[j] - math.hypot(ox, oy)
                        if depth > deepest:
                            deepest, kd = depth, j
                if deepest > 0.0:
                    offx, offy = tx - cx[kd], ty - cy[kd]
                    nrm = math.hypot(offx, offy)
                    ux, uy = (offx / nrm, offy / nrm) if nrm > 0.0 else (1.0, 0.0)
                    rim = ri[kd] + g.xi
                    tx, ty = cx[kd] + rim * ux, cy[kd] + rim * uy
                    shadowed = True

            # hindering bodies: segment robot -> target meets the circle of influence
            pqx, pqy = tx - 0.0, ty - 0.0
            len2 = pqx * pqx + pqy * pqy
            closest, best, hindered = 0, np.inf, False
            for j in range(kk if has_node else 0):
                if not considered[j]:
                    continue
                t = _clip(((cx[j] - 0.0) * pqx + (cy[j] - 0.0) * pqy) / (len2 if len2 > 0.0 else 1.0), 0.0, 1.0)
                gx, gy = (0.0 + t * pqx) - cx[j], (0.0 + t * pqy) - cy[j]
                if gx * gx + gy * gy <= ri[j] * ri[j]:
                    hindered = True
                    clearance = math.hypot(cx[j], cy[j]) - ri[j]
                    if clearance < best:
                        closest, best = j, clearance
            # the latched body, found again by its predicted position
            matched, best = 0, np.inf
            for j in range(kk if was_avoiding else 0):
                dx, dy = cx[j] - pbx, cy[j] - pby
                if (considered[j] and (j >= k_o) == was_robot and abs(dx) <= g.match_tolerance
                        and abs(dy) <= g.match_tolerance):
                    d = math.hypot(dx, dy)
                    if d < best:
                        matched, best = j, d
            if not best <= g.match_tolerance:
                matched = -1
            hold = g.chatter_guard and has_node and was_avoiding and matched >= 0 and now < hold_until
            k = matched if hold else (closest if hindered else -1)
            avoiding = k >= 0
            k = max(k, 0)
            body[w, i], held[w, i], target[w, i, 0], target[w, i, 1] = (k if avoiding else -1), hold, tx, ty
            is_robot = k >= k_o and avoiding
            sbx, sby, s_r_i = cx[k], cy[k], ri[k]

            # direction and phase (control.limit_cycle.obstacle_frame, avoidance_direction, cycle_radius)
            relx, rely = -sbx, -sby
            trx, try_ = tx - sbx, ty - sby
            nrm = math.hypot(trx, try_)
            safe = nrm if nrm > 0.0 else 1.0
            e1 = trx / safe if nrm > 0.0 else 1.0
            e2 = try_ / safe if nrm > 0.0 else 0.0
            x_o = relx * e1 + rely * e2
            y_o = -relx * e2 + rely * e1
            same = avoiding and was_avoiding and k == matched
            gx, gy = sbx - pbx, sby - pby
            nearby = avoiding and was_avoiding and math.hypot(gx, gy) < g.keep_range * was_r_i
            keep_s = g.latch and (same or nearby) and was_s != 0
            s = (was_s if keep_s else (1 if y_o >= 0.0 else -1)) if avoiding else 0
            repulsive = x_o >= 0.0
            rc = s_r_i + g.xi if repulsive else s_r_i - g.xi
            switch = avoiding != was_avoiding or (avoiding and not same)
            if switch:
                for c in range(history - 1, 0, -1):
                    times[c] = times[c - 1]
                times[0] = now
            if switch and now - times[history - 1] <= g.window:
                hold_until = now + g.hold
            switched[w, i], r_c[w, i] = switch, (rc if avoiding else 0.0)

            o_avoiding[w, i], o_body_is_robot[w, i], o_s[w, i] = avoiding, is_robot, s
            o_body_xy[w, i, 0], o_body_xy[w, i, 1] = sbx, sby
            o_body_vel[w, i, 0], o_body_vel[w, i, 1] = vx[k], vy[k]
            o_r_i[w, i] = s_r_i if avoiding else 0.0
            o_switch_times[w, i] = times
            o_hold_until[w, i], o_time[w, i] = hold_until, now + dt
            o_repulsive[w, i], o_shadowed[w, i] = repulsive and avoiding, shadowed and has_node
            o_present[w, i], o_node_index[w, i] = present, ob[c_idx]
            o_node_xy[w, i, 0], o_node_xy[w, i, 1] = ob[c_nx], ob[c_ny]
            o_node_vel[w, i, 0], o_node_vel[w, i, 1] = ob[c_nvx], ob[c_nvy]

            nvx_, nvy_ = ob[c_nvx], ob[c_nvy]
            v_t[w, i] = 0.0 if shadowed and has_node else math.sqrt(nvx_ * nvx_ + nvy_ * nvy_)
            d_target = math.sqrt(tx * tx + ty * ty)
            d_av = math.sqrt(relx * relx + rely * rely) if g.speed_to_obstacle else d_target
            x_att[w, i] = -(d_target * d_target) / g.sigma2
            x_av[w, i] = -(d_av * d_av) / g.sigma2


@jit
def _field(relx, rely, s, rc, g):
    """cycle_field at rel = p_robot - O (m) for direction s and radius R_c: (f_x, f_y), the
    position in field units (x, y), the field's c and its length unit."""
    unit = rc if g.normalized else 1.0
    x, y = relx / unit, rely / unit
    c = 1.0 if g.normalized else rc
    gg = c * c - x * x - y * y
    return s * y + g.mu * x * gg, -s * x + g.mu * y * gg, x, y, gg, unit


@jit
def _compensation(relx, rely, bvx, bvy, is_robot, g):
    """ReferencePolicy._compensation for one robot: velocity (m/s) added to the field's."""
    if g.compensation == 0:
        return 0.0, 0.0
    if g.compensation == 2 or not is_robot:
        return bvx, bvy
    if g.compensation == 3:
        return 0.0, 0.0
    dist = math.sqrt(relx * relx + rely * rely)
    safe = dist if dist > 0.0 else 1.0
    hx, hy = relx / safe, rely / safe
    approach = _max(bvx * hx + bvy * hy, 0.0)
    return approach * hx, approach * hy


@jit
def fields(out, work, g):
    """After select and numpy's exp and gamma: the speeds of eq. (20a), the argument of eq. (12)'s
    arcsin and the velocity u whose direction is eq. (19)'s set-point, into work."""
    (fresh, has, node_switch, body, held, switched, r_c, v_t, target, x_att, x_av, theta_t, gamma, e_att, e_av,
     v_att, v_field, d_s, unreachable, asin_arg, u, speed, v_obs) = work[:23]
    body_xy, body_is_robot, s_out, body_vel = out[1], out[2], out[4], out[8]
    nb, n = v_t.shape
    for w in range(nb):
        for i in range(n):
            vt = v_t[w, i]
            va = _clip(g.v_max - (g.v_max - vt) * e_att[w, i], 0.0, g.v_max)
            d_s[w, i] = math.hypot(target[w, i, 0], target[w, i, 1])
            arg = (vt / va if va > 0.0 else 0.0) * np.sin(theta_t[w, i] - gamma[w, i])
            unreachable[w, i] = abs(arg) > 1.0 + 1e-9
            asin_arg[w, i] = _clip(arg, -1.0, 1.0)
            vf = _clip(g.v_max - (g.v_max - vt) * e_av[w, i], 0.0, g.v_max)
            v_att[w, i], v_field[w, i] = va, vf
            relx, rely = -body_xy[w, i, 0], -body_xy[w, i, 1]
            ox, oy = _compensation(relx, rely, body_vel[w, i, 0], body_vel[w, i, 1], body_is_robot[w, i], g)
            v_obs[w, i, 0], v_obs[w, i, 1] = ox, oy
            avoiding = body[w, i] >= 0
            fx, fy = _field(relx, rely, float(s_out[w, i]) if avoiding else 1.0, r_c[w, i] if avoiding else 1.0, g)[:2]
            nrm = math.hypot(fx, fy)
            safe = 1.0 if nrm < 1e-12 else nrm
            hx, hy = (0.0, 0.0) if nrm < 1e-12 else (fx / safe, fy / safe)
            ux, uy = vf * hx + ox, vf * hy + oy
            speed2 = ux * ux + uy * uy
            speed[w, i] = math.sqrt(speed2)
            u[w, i, 0], u[w, i, 1] = (hx, hy) if speed2 < 1e-18 else (ux, uy)


@jit
def law(obs, heads, k_o, k_r, mem, out, work, g, limits, diag, actions):
    """After fields and numpy's arcsin and atan2(u): set-points, rates, speed barrier, restarts,
    eqs. (20)-(23) with saturation; the rest of out, the diagnostics diag and the unit actions
    (B, N, 2) float32 for limits = (v_max m/s, omega_max rad/s, allow_reverse) of the scenario."""
    m_s, m_theta_s, m_repulsive, m_shadowed, m_frozen = mem[4], mem[9], mem[10], mem[14], mem[15]
    (o_avoiding, o_body_xy, o_body_is_robot, o_r_i, o_s, o_switch_times, o_hold_until, o_time, o_body_vel,
     o_theta_s, o_repulsive, o_node_index, o_node_xy, o_node_vel, o_shadowed, o_frozen, o_present, o_progress) = out
    (fresh, has, node_switch, body, held, switched, r_c, v_t, target, x_att, x_av, theta_t, gamma, e_att, e_av,
     v_att, v_field, d_s, unreachable, asin_arg, u, speed, v_obs, asin, theta_u) = work
    (d_mode, d_obstacle, d_obstacle_is_robot, d_obstacle_xy, d_direction, d_phase, d_setpoint, d_lyapunov,
     d_omega_s, d_v, d_omega, d_shadowed, d_held, d_unreachable) = diag
    c_v, c_w, c_rad, c_prog, c_has, c_idx, c_nx, c_ny, c_nvx, c_nvy, c_obst, c_rob = heads
    v_limit, omega_limit, allow_reverse = limits
    nb, n = v_t.shape
    kk = k_o + k_r
    dt = g.dt
    ob = np.empty(obs.shape[2])
    for w in range(nb):
        for i in range(n):
            ob[:] = obs[w, i]
            new = fresh[w, i]
            avoid = body[w, i] >= 0
            # attraction set-point, eq. (12) (control.attraction.attraction_setpoint)
            vt, tt = v_t[w, i], theta_t[w, i]
            th_att = gamma[w, i] if unreachable[w, i] else gamma[w, i] + asin[w, i]
            frozen = d_s[w, i] < g.eps_d
            if frozen:
                th_att = tt if vt > 0.0 else 0.0
            prev = 0.0 if new else m_theta_s[w, i]
            w_att = 0.0 if frozen else _wrap(th_att + ob[c_w] * dt - prev) / dt
            # avoidance set-point, eq. (19)
            th_av = theta_u[w, i]
            v_av = _min(speed[w, i], g.v_max)
            if g.turn_before_go:
                v_av = v_av * _max(0.0, np.cos(_wrap(th_av - 0.0)))
            theta_s = th_av if avoid else th_att
            v = v_av if avoid else v_att[w, i]
            # speed barrier against every observed body (ReferencePolicy._barrier)
            if g.barrier > 0.0:
                lowest = np.inf
                for j in range(kk):
                    at = c_obst + 6 * j if j < k_o else c_rob + 6 * (j - k_o)
                    x, y = ob[at + 1], ob[at + 2]
                    if not (ob[at] > 0.5 and x > 0.0):  # bodies behind impose nothing (cos <= 1e-9)
                        continue
                    dist = math.sqrt(x * x + y * y)
                    safe = dist if dist > 0.0 else 1.0
                    bearing = x / safe
                    if bearing > 1e-9:
                        robot = j >= k_o
                        gap = (0.5 if robot else 1.0) * (dist - ob[at + 3] - ob[c_rad] - g.barrier_margin)
                        allowance = 0.0 if robot else (ob[at + 4] * x + ob[at + 5] * y) / safe
                        lowest = _min(lowest, (g.barrier * gap + allowance) / bearing)
                v = _min(v, _max(lowest, 0.0))
            # the set-point's rate along the robot's motion this period (compensated_setpoint)
            relx, rely = -o_body_xy[w, i, 0], -o_body_xy[w, i, 1]
            bvx, bvy = o_body_vel[w, i, 0], o_body_vel[w, i, 1]
            ox, oy = v_obs[w, i, 0], v_obs[w, i, 1]
            s = float(o_s[w, i]) if avoid else 1.0
            fx, fy, x, y, gg, unit = _field(relx, rely, s, r_c[w, i] if avoid else 1.0, g)
            rvx, rvy = v - bvx, 0.0 - bvy
            j00 = g.mu * (gg - 2.0 * x * x) / unit
            j01 = (s - 2.0 * g.mu * x * y) / unit
            j10 = (-s - 2.0 * g.mu * x * y) / unit
            j11 = g.mu * (gg - 2.0 * y * y) / unit
            fdx, fdy = j00 * rvx + j01 * rvy, j10 * rvx + j11 * rvy
            nrm = math.hypot(fx, fy)
            singular = nrm < 1e-12
            safe = 1.0 if singular else nrm
            hx, hy = (0.0, 0.0) if singular else (fx / safe, fy / safe)
            along = hx * fdx + hy * fdy
            hdx, hdy = (fdx - hx * along) / safe, (fdy - hy * along) / safe
            vf = v_field[w, i]
            ux, uy = vf * hx + ox, vf * hy + oy
            udx, udy = vf * hdx, vf * hdy
            speed2 = ux * ux + uy * uy
            u2 = speed2
            if speed2 < 1e-18:
                ux, uy, udx, udy = hx, hy, hdx, hdy
                u2 = _max(ux * ux + uy * uy, 1e-300)
            w_av = 0.0 if singular else (ux * udy - uy * udx) / u2
            # omega_S restarts from 0 whenever the set-point is not last period's continued
            repulsive, shadowed = o_repulsive[w, i], o_shadowed[w, i]
            restart = (new or switched[w, i] or o_s[w, i] != (0 if new else m_s[w, i])
                       or repulsive != (m_repulsive[w, i] and not new) or node_switch[w, i]
                       or shadowed != (m_shadowed[w, i] and not new)
                       or (not avoid and frozen != (m_frozen[w, i] and not new)))
            omega_s = 0.0 if restart else _clip(w_av if avoid else w_att, -g.omega_max, g.omega_max)
            tilde = _wrap(theta_s - 0.0)
            omega = _clip(omega_s + g.k1 * tilde, -g.omega_max, g.omega_max)
            room = _max(g.v_wheel_max - 0.5 * abs(omega) * g.wheel_base, 0.0)
            v = _clip(v, -room, room)
            on = has[w, i]
            v, omega = (v, omega) if on else (0.0, 0.0)
            o_theta_s[w, i], o_frozen[w, i] = theta_s, frozen

            shown = avoid and on
            d_mode[w, i] = (1 if avoid else 0) if on else -1
            d_obstacle[w, i] = body[w, i] if shown else -1
            d_obstacle_is_robot[w, i] = o_body_is_robot[w, i] and shown
            d_obstacle_xy[w, i, 0] = o_body_xy[w, i, 0] if shown else np.nan
            d_obstacle_xy[w, i, 1] = o_body_xy[w, i, 1] if shown else np.nan
            d_direction[w, i] = o_s[w, i] if shown else 0
            d_phase[w, i] = (2 if repulsive else 1) if shown else 0
            d_setpoint[w, i] = _wrap(theta_s) if on else np.nan
            d_lyapunov[w, i] = 0.5 * (tilde * tilde) if on else 0.0
            d_omega_s[w, i], d_v[w, i], d_omega[w, i] = omega_s, v, omega
            d_shadowed[w, i], d_held[w, i] = shadowed and on, held[w, i] and on
            d_unreachable[w, i] = unreachable[w, i] and not frozen and on and not shown
            a0 = v / v_limit if allow_reverse else 2.0 * v / v_limit - 1.0
            actions[w, i, 0] = _clip(a0, -1.0, 1.0)
            actions[w, i, 1] = _clip(omega / omega_limit, -1.0, 1.0)
