"""Optional compiled kernels (numba) for the per-step hot path, with results identical to numpy.

Installed with the `fast` extra (`pip install formation-env[fast]`); without numba, or with the
environment variable ``FORMATION_ENV_NUMBA=0``, every caller runs its numpy code instead.
`enabled` is read at each call, so tests can compare both paths in one process.

Identical means bit for bit, which constrains what a kernel may compute itself. Plain IEEE
operations (+, -, *, /, sqrt, comparisons) round the same in numpy and in numba, which does not
contract a * b + c into a fused multiply-add. numpy's complex multiply and complex abs, exp and
arctan2 run SIMD code that rounds differently from libm (measured on this project's machines),
so kernels take any such value from numpy, and the numpy paths they mirror compute lengths as
sqrt(x * x + y * y) (`world.length`) and spell rotations out in real arithmetic. Kernels call
sin and cos themselves: numpy's float64 versions are libm's, which `_same_trig_as_numpy` checks
at import (the kernels stay off where it fails).
"""

from __future__ import annotations

import os
import warnings

import numpy as np

try:
    import numba
except ImportError:  # the numpy paths are complete on their own
    numba = None

available = numba is not None


def _jit(fn):
    return numba.njit(cache=True, nogil=True)(fn) if available else fn


@_jit
def _trig(x, out):
    for i in range(len(x)):
        out[0, i], out[1, i] = np.sin(x[i]), np.cos(x[i])


def _same_trig_as_numpy():
    """Whether numba's sin and cos give numpy's bits here, on 4096 angles up to 1000 rad. Both
    call libm on the machines this project knows; a numpy that ran its own SIMD versions would
    fail this at once (its exp and arctan2 differ from libm on ~10 % of such inputs)."""
    x = np.concatenate([np.random.default_rng(0).uniform(-20.0, 20.0, 4000), np.linspace(-1000.0, 1000.0, 96)])
    out = np.empty((2, len(x)))
    _trig(x, out)
    return out[0].tobytes() == np.sin(x).tobytes() and out[1].tobytes() == np.cos(x).tobytes()


if available and not _same_trig_as_numpy():
    warnings.warn("formation_env.kernels: numba's sin/cos differ from numpy's on this machine; "
                  "the compiled kernels are off (episodes would not match the numpy engine)", stacklevel=2)
    available = False
enabled = available and os.environ.get("FORMATION_ENV_NUMBA", "1") != "0"


@_jit
def _nearest(gap, k, order, kept):
    """order[:k] = indices of the k smallest of gap (J,), nearest first, ties to the lower
    index: numpy's stable argsort, cut at k. kept: scratch of length >= k."""
    held = 0
    for j in range(len(gap)):
        g = gap[j]
        if held == k and not g < kept[k - 1]:
            continue
        pos = min(held, k - 1)
        while pos > 0 and g < kept[pos - 1]:  # strict: an equal gap stays after the lower index
            kept[pos] = kept[pos - 1]
            order[pos] = order[pos - 1]
            pos -= 1
        kept[pos] = g
        order[pos] = j
        held = min(held + 1, k)


@_jit
def _block(out, b, i, at, valid, x, y, radius, vx, vy, c, s):
    """One neighbour's 6 fields at out[b, i, at:]: mask, then body - robot offset (x, y) m,
    radius m and velocity (vx, vy) m/s rotated into the frame of heading (c, s); times 0 when
    not valid, as numpy multiplies by the mask (times 1 leaves every value's bits as they are)."""
    keep = 1.0 if valid else 0.0
    out[b, i, at] = keep
    out[b, i, at + 1] = (x * c + y * s) * keep
    out[b, i, at + 2] = (y * c - x * s) * keep
    out[b, i, at + 3] = radius * keep
    out[b, i, at + 4] = (vx * c + vy * s) * keep
    out[b, i, at + 5] = (vy * c - vx * s) * keep


@_jit
def observe(out, pose, velocity, radius, active, progress, assigned, node_pos, node_vel, node_heading,
            obstacles, obstacle_pos, obstacle_vel, obstacle_radius, obstacle_mask, robots, observed):
    """Fill out (B, N, size) float32, zeroed, exactly as ObservationLayout.build's numpy path.

    World arrays as in World: pose (B, N, 3), velocity (B, N, 2), radius, active (B, N),
    obstacle_pos, obstacle_vel (B, M, 2), obstacle_radius, obstacle_mask (B, M). progress (B,),
    assigned (B, N) node or -1, node_pos, node_vel (B, K, 2), node_heading (B, K) rad,
    observed (B, N).
    obstacles, robots: neighbour slots of each kind (0: that kind is skipped).

    Offsets, lengths and radius sums are recomputed here with the operations World uses
    (`world.length`, r_i + r_j), which is cheaper than reading its batch-last geometry.
    """
    nb, n = radius.shape
    m = obstacle_radius.shape[1]
    ko, kr = min(obstacles, m), min(robots, n)
    order = np.empty(max(ko, kr, 1), np.int64)
    kept = np.empty(max(ko, kr, 1))
    gap_o, gap_r = np.empty(m), np.empty(n)
    robot_start = 12 + 6 * obstacles
    cos_th, sin_th = np.cos(pose[:, :, 2]), np.sin(pose[:, :, 2])
    for b in range(nb):
        for i in range(n):
            x, y, r = pose[b, i, 0], pose[b, i, 1], radius[b, i]
            c, s = cos_th[b, i], sin_th[b, i]
            a = assigned[b, i]
            has = a >= 0
            node = max(a, 0)  # node 0 stands in, then zeroed, as in numpy
            rel = node_heading[b, node] - pose[b, i, 2]
            dx, dy = node_pos[b, node, 0] - x, node_pos[b, node, 1] - y
            vx, vy = node_vel[b, node, 0], node_vel[b, node, 1]
            keep = 1.0 if has else 0.0
            out[b, i, 0], out[b, i, 1], out[b, i, 2], out[b, i, 3] = velocity[b, i, 0], velocity[b, i, 1], r, progress[b]
            out[b, i, 4], out[b, i, 5] = keep, a
            out[b, i, 6] = (dx * c + dy * s) * keep
            out[b, i, 7] = (dy * c - dx * s) * keep
            out[b, i, 8] = np.cos(rel) * keep
            out[b, i, 9] = np.sin(rel) * keep
            out[b, i, 10] = (vx * c + vy * s) * keep
            out[b, i, 11] = (vy * c - vx * s) * keep
            if ko:
                for j in range(m):
                    ox, oy = x - obstacle_pos[b, j, 0], y - obstacle_pos[b, j, 1]
                    gap_o[j] = np.sqrt(ox * ox + oy * oy) - (r + obstacle_radius[b, j]) if obstacle_mask[b, j] else np.inf
                _nearest(gap_o, ko, order, kept)
                for slot in range(ko):
                    j = order[slot]
                    _block(out, b, i, 12 + 6 * slot, obstacle_mask[b, j], -(x - obstacle_pos[b, j, 0]),
                           -(y - obstacle_pos[b, j, 1]), obstacle_radius[b, j], obstacle_vel[b, j, 0],
                           obstacle_vel[b, j, 1], c, s)
            if kr and n > 1:
                for j in range(n):
                    ox, oy = x - pose[b, j, 0], y - pose[b, j, 1]
                    seen = j != i and active[b, j]
                    gap_r[j] = np.sqrt(ox * ox + oy * oy) - (r + radius[b, j]) if seen else np.inf
                _nearest(gap_r, kr, order, kept)
                for slot in range(kr):
                    j = order[slot]
                    v = velocity[b, j, 0]
                    _block(out, b, i, robot_start + 6 * slot, j != i and active[b, j], -(x - pose[b, j, 0]),
                           -(y - pose[b, j, 1]), radius[b, j], v * cos_th[b, j], v * sin_th[b, j], c, s)
            if not observed[b, i]:
                out[b, i] *= 0.0
    return out


@_jit
def _wrap(a):
    """world.wrap_angle of one angle (rad): Python's float % rounds as np.mod does."""
    return np.pi - (np.pi - a) % (2.0 * np.pi)


@_jit
def _arc(pose, v, omega, dt):
    """In place, pose (3,) = (x m, y m, theta rad) along the exact unicycle arc of (v m/s,
    omega rad/s) over dt s, operation for operation as world.integrate_unicycle."""
    half = 0.5 * omega * dt
    zero = 1.0 if half == 0.0 else 0.0
    chord = v * dt * (np.sin(half) / (half + zero) + zero)
    theta = pose[2]
    pose[0] = pose[0] + chord * np.cos(theta + half)
    pose[1] = pose[1] + chord * np.sin(theta + half)
    pose[2] = _wrap(theta + 2.0 * half)


@_jit
def integrate(pose, velocity, controls, active, dt):
    """In place, as World.step's numpy path: active robots of pose (B, N, 3) move along the exact
    unicycle arc of controls (B, N, 2) = (v m/s, omega rad/s) over dt s, and velocity (B, N, 2)
    takes their controls."""
    nb, n = active.shape
    for b in range(nb):
        for i in range(n):
            if active[b, i]:
                _arc(pose[b, i], controls[b, i, 0], controls[b, i, 1], dt)
                velocity[b, i, 0], velocity[b, i, 1] = controls[b, i, 0], controls[b, i, 1]


@_jit
def advance_targets(target, dt):
    """In place: each main target (B, 5) = (x, y, theta, v, omega) along its arc over dt s."""
    for b in range(target.shape[0]):
        _arc(target[b, :3], target[b, 3], target[b, 4], dt)


@_jit
def node_motion(target, distance, angle, pos, vel, moving):
    """Node positions pos (B, K, 2) m, velocities vel (B, K, 2) m/s and whether each moves
    (B, K) bool, from the main target (B, 5) and the shape distance, angle (B, K), operation
    for operation as structure.node_states (whose headings need numpy's arctan2)."""
    nb, k = distance.shape
    for b in range(nb):
        x, y, th, v, om = target[b, 0], target[b, 1], target[b, 2], target[b, 3], target[b, 4]
        vc, vs = v * np.cos(th), v * np.sin(th)
        for j in range(k):
            a = th + angle[b, j]
            c, s = np.cos(a), np.sin(a)
            d = distance[b, j]
            pos[b, j, 0], pos[b, j, 1] = x + d * c, y + d * s
            w = om * d
            vx, vy = vc - w * s, vs + w * c
            vel[b, j, 0], vel[b, j, 1] = vx, vy
            moving[b, j] = vx * vx + vy * vy > 1e-24


@_jit
def _node_distance(pose, node_pos, b, i, k):
    """|robot i - node k| m in world b, as Simulation's robot-node distances (world.length)."""
    dx, dy = pose[b, i, 0] - node_pos[b, k, 0], pose[b, i, 1] - node_pos[b, k, 1]
    return np.sqrt(dx * dx + dy * dy)


@_jit
def priority_assignment(pose, node_pos, node_mask, present, priority, previous, hysteresis, out):
    """The paper's Algorithm 1 into out (B, N) int64 (-1: no node), equal to
    assignment.priority_assignment: present robots, best priority (lowest value) first, take
    their nearest free node, ties to the lower node index; a robot's previous node counts
    `hysteresis` m nearer. Serial dictatorship, which the numpy code computes as the unique
    stable matching. pose (B, N, 3), node_pos (B, K, 2), node_mask (B, K), present (B, N),
    priority, previous (B, N)."""
    nb, n = present.shape
    k = node_mask.shape[1]
    order = np.empty(n, np.int64)
    taken = np.empty(k, np.bool_)
    for b in range(nb):
        count = 0
        for i in range(n):  # present robots in priority order (insertion sort; priorities distinct)
            out[b, i] = -1
            if present[b, i]:
                pos = count
                while pos > 0 and priority[b, order[pos - 1]] > priority[b, i]:
                    order[pos] = order[pos - 1]
                    pos -= 1
                order[pos] = i
                count += 1
        taken[:] = False
        for r in range(count):
            i = order[r]
            best, best_cost = -1, np.inf
            for j in range(k):
                if node_mask[b, j] and not taken[j]:
                    cost = _node_distance(pose, node_pos, b, i, j)
                    if hysteresis > 0.0 and previous[b, i] == j:
                        cost = cost - hysteresis
                    if best < 0 or cost < best_cost:
                        best, best_cost = j, cost
            if best >= 0:
                out[b, i] = best
                taken[best] = True


@_jit
def distance_error(pose, node_pos, assigned, out):
    """Distance out (B, N) m of each robot to its assigned node, 0 without one."""
    nb, n = assigned.shape
    for b in range(nb):
        for i in range(n):
            a = assigned[b, i]
            out[b, i] = _node_distance(pose, node_pos, b, i, a) if a >= 0 else 0.0


@_jit
def touching(pose, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi, walls, gap,
             rr, ro, rw):
    """Pairwise contact flags at pose (B, N, 3), OR-ed into rr (N, N, B), ro (N, M, B), rw (N, B)
    bool: a pair counts as World's masked sums say (both robots active, i != j; robot active and
    obstacle real; an active robot and the arena) and touches when its overlap depth
    r_i + r_j - |z_i - z_j| (or the wall depth from the bounds lo, hi (B, N, 2)) exceeds -gap m.
    With gap = 0 this flags the attempted overlaps of World.step. Returns (B,) bool: any flag
    set in that world by this call."""
    nb, n = active.shape
    m = obstacle_radius.shape[1]
    hit = np.zeros(nb, np.bool_)
    for b in range(nb):
        for i in range(n):
            if not active[b, i]:
                continue
            x, y, r = pose[b, i, 0], pose[b, i, 1], radius[b, i]
            for j in range(i + 1, n):
                if active[b, j]:
                    dx, dy = x - pose[b, j, 0], y - pose[b, j, 1]
                    if (r + radius[b, j]) - np.sqrt(dx * dx + dy * dy) > -gap:
                        rr[i, j, b] = rr[j, i, b] = hit[b] = True
            for j in range(m):
                if obstacle_mask[b, j]:
                    dx, dy = x - obstacle_pos[b, j, 0], y - obstacle_pos[b, j, 1]
                    if (r + obstacle_radius[b, j]) - np.sqrt(dx * dx + dy * dy) > -gap:
                        ro[i, j, b] = hit[b] = True
            if walls:
                depth = max(max(lo[b, i, 0] - x, x - hi[b, i, 0]), max(lo[b, i, 1] - y, y - hi[b, i, 1]))
                if depth > -gap:
                    rw[i, b] = hit[b] = True
    return hit


@_jit
def contact_events(rr, ro, rw, prev_rr, prev_ro, prev_rw, robot, obstacle, wall, any_touch):
    """Contact events that started now, as World._contact_events: robot, obstacle, wall (B, N)
    int64 (zeroed) count the pairs of rr (N, N, B), ro (N, M, B), rw (N, B) set now and not in
    the prev_* flags; any_touch (B, N) bool is set where robot i touches anything."""
    n, m, nb = ro.shape
    for b in range(nb):
        for i in range(n):
            for j in range(n):
                if rr[i, j, b]:
                    any_touch[b, i] = True
                    robot[b, i] += not prev_rr[i, j, b]
            for j in range(m):
                if ro[i, j, b]:
                    any_touch[b, i] = True
                    obstacle[b, i] += not prev_ro[i, j, b]
            if rw[i, b]:
                any_touch[b, i] = True
                wall[b, i] = not prev_rw[i, b]


@_jit
def _overlaps(zx, zy, b, i, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi, walls, tol):
    """Whether robot i of world b, centres (zx, zy) (N,) m, overlaps a robot, an obstacle or a
    wall by more than tol m (world._overlapping for one robot)."""
    n, m = len(zx), obstacle_radius.shape[1]
    for j in range(n):
        if j != i and active[b, i] and active[b, j]:
            dx, dy = zx[i] - zx[j], zy[i] - zy[j]
            if (radius[b, i] + radius[b, j]) - np.sqrt(dx * dx + dy * dy) > tol:
                return True
    for j in range(m):
        if active[b, i] and obstacle_mask[b, j]:
            dx, dy = zx[i] - obstacle_pos[b, j, 0], zy[i] - obstacle_pos[b, j, 1]
            if (radius[b, i] + obstacle_radius[b, j]) - np.sqrt(dx * dx + dy * dy) > tol:
                return True
    if walls and active[b, i]:
        x, y = zx[i], zy[i]
        if max(max(lo[b, i, 0] - x, x - hi[b, i, 0]), max(lo[b, i, 1] - y, y - hi[b, i, 1])) > tol:
            return True
    return False


@_jit
def _push(ox, oy, depth):
    """The push (x, y) m along offset (ox, oy) out of an overlap of `depth` m; +x when the
    centres coincide (world._pushes)."""
    d = np.sqrt(ox * ox + oy * oy)
    if d > 0.0:
        f = depth / d
        return ox * f, oy * f
    return depth, 0.0


@_jit
def resolve(pose, start_xy, worlds, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi,
            walls, passes, tol):
    """World._resolve for `worlds` (indices), in place on pose (B, N, 3): Jacobi projection
    passes, then robots still overlapping by more than tol m go back to start_xy (B, N, 2).

    Every operation as in numpy, down to the signs of zeros: centres enter as as_complex builds
    them (x + re(1j y)), every robot of a world takes its (possibly zero) move each pass, and a
    world stops at the first pass that changes nothing."""
    n, m = radius.shape[1], obstacle_radius.shape[1]
    zx, zy = np.empty(n), np.empty(n)
    mx, my = np.empty(n), np.empty(n)
    stuck = np.empty(n, np.bool_)
    for b in worlds:
        for i in range(n):
            zx[i] = pose[b, i, 0] + (0.0 * pose[b, i, 1] - 0.0)
            zy[i] = pose[b, i, 1]
        busy = True
        for _ in range(passes):
            busy = False
            if m:  # obstacles are immovable: the robot takes the whole correction
                for i in range(n):
                    mx[i] = my[i] = 0.0
                    for j in range(m):
                        if active[b, i] and obstacle_mask[b, j]:
                            ox, oy = zx[i] - obstacle_pos[b, j, 0], zy[i] - obstacle_pos[b, j, 1]
                            depth = (radius[b, i] + obstacle_radius[b, j]) - np.sqrt(ox * ox + oy * oy)
                            if depth > 0.0:
                                px, py = _push(ox, oy, depth)
                                mx[i] += px
                                my[i] += py
                                busy = True
                for i in range(n):
                    zx[i] = zx[i] + mx[i]
                    zy[i] = zy[i] + my[i]
            for i in range(n):  # two robots share it equally
                mx[i] = my[i] = 0.0
                for j in range(n):
                    if j != i and active[b, i] and active[b, j]:
                        ox, oy = zx[i] - zx[j], zy[i] - zy[j]
                        depth = (radius[b, i] + radius[b, j]) - np.sqrt(ox * ox + oy * oy)
                        if depth > 0.0:
                            px, py = _push(ox, oy, depth)
                            mx[i] += px
                            my[i] += py
                            busy = True
            for i in range(n):
                zx[i] = zx[i] + 0.5 * mx[i]
                zy[i] = zy[i] + 0.5 * my[i]
            if walls:
                for i in range(n):
                    cx = min(max(zx[i], lo[b, i, 0]), hi[b, i, 0])
                    cy = min(max(zy[i], lo[b, i, 1]), hi[b, i, 1])
                    cx, cy = cx + (0.0 * cy - 0.0), cy + 0.0  # clip(x) + 1j * clip(y), as numpy adds it
                    busy |= cx != zx[i] or cy != zy[i]
                    zx[i], zy[i] = cx, cy
            if not busy:
                break
        if busy:
            for i in range(n):
                stuck[i] = _overlaps(zx, zy, b, i, radius, active, obstacle_pos, obstacle_radius, obstacle_mask,
                                     lo, hi, walls, tol)
            while stuck.any():
                for i in range(n):
                    if stuck[i]:
                        zx[i], zy[i] = start_xy[b, i, 0], start_xy[b, i, 1]
                for i in range(n):
                    away = zx[i] != start_xy[b, i, 0] or zy[i] != start_xy[b, i, 1]
                    stuck[i] = away and _overlaps(zx, zy, b, i, radius, active, obstacle_pos, obstacle_radius,
                                                  obstacle_mask, lo, hi, walls, tol)
        for i in range(n):
            pose[b, i, 0], pose[b, i, 1] = zx[i], zy[i]


@_jit
def step_world(pose, velocity, controls, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi,
               walls, dt, passes, tol, gap, prev_rr, prev_ro, prev_rw):
    """World.step after the obstacles moved, in one call: integrate, flag the attempted
    overlaps, resolve the worlds that have one, flag the contacts (depth > -gap m) and count
    the new ones against the previous flags prev_rr (N, N, B), prev_ro (N, M, B), prev_rw (N, B).

    Returns the new flags rr, ro, rw (same shapes), touching (B, N) bool and the contact event
    counts robot, obstacle, wall (B, N) int64; pose and velocity are updated in place.
    """
    nb, n = active.shape
    m = obstacle_radius.shape[1]
    start_xy = pose[:, :, :2].copy()
    integrate(pose, velocity, controls, active, dt)
    rr, ro, rw = np.zeros((n, n, nb), np.bool_), np.zeros((n, m, nb), np.bool_), np.zeros((n, nb), np.bool_)
    clash = touching(pose, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi, walls, 0.0, rr, ro, rw)
    worlds = np.flatnonzero(clash)
    if len(worlds):
        resolve(pose, start_xy, worlds, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi,
                walls, passes, tol)
    touching(pose, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi, walls, gap, rr, ro, rw)
    robot, obstacle, wall = np.zeros((nb, n), np.int64), np.zeros((nb, n), np.int64), np.zeros((nb, n), np.int64)
    any_touch = np.zeros((nb, n), np.bool_)
    contact_events(rr, ro, rw, prev_rr, prev_ro, prev_rw, robot, obstacle, wall, any_touch)
    return rr, ro, rw, any_touch, robot, obstacle, wall


@_jit
def controls(actions, present, v_max, omega_max, allow_reverse, out):
    """Simulation.controls into out (B, N, 2): actions (B, N, 2) in [-1, 1] to (v m/s, omega
    rad/s), zero where present (B, N) is False."""
    nb, n = present.shape
    half = 0.5 * v_max
    for b in range(nb):
        for i in range(n):
            a0, a1 = actions[b, i, 0], actions[b, i, 1]
            v = a0 * v_max if allow_reverse else (a0 + 1.0) * half
            w = a1 * omega_max
            out[b, i, 0] = v if present[b, i] else 0.0
            out[b, i, 1] = w if present[b, i] else 0.0


@_jit
def reward(weights, error, contacts_robot, contacts_obstacle, contacts_wall, touching, omega, omega_max,
           precision_term, proximity_term, dt, per_second, counted, out):
    """rewards.reward into out (B, N), operation for operation: weights = (distance, collision,
    contact, turning, precision, proximity); error (B, N) m; contact event counts (B, N) int;
    touching (B, N) bool; omega (B, N) rad/s; precision_term = where(has node, exp(-e / scale),
    0) and proximity_term = clip(1 - gap / margin, 0, 1) (B, N), from numpy, read only when
    their weight is nonzero; counted (B, N): present or just terminated (others get 0)."""
    w_distance, w_collision, w_contact, w_turning, w_precision, w_proximity = weights
    nb, n = error.shape
    for b in range(nb):
        for i in range(n):
            r = -w_distance * error[b, i]
            if w_collision:
                r = r - w_collision * (contacts_robot[b, i] + contacts_obstacle[b, i] + contacts_wall[b, i])
            if w_contact:
                r = r - w_contact * (1.0 if touching[b, i] else 0.0)
            if w_turning:
                r = r - w_turning * abs(omega[b, i]) / omega_max
            if w_precision:
                r = r + w_precision * precision_term[b, i]
            if w_proximity:
                r = r - w_proximity * proximity_term[b, i]
            if per_second:
                r = r * dt
            out[b, i] = r if counted[b, i] else 0.0
