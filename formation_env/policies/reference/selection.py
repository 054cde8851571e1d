"""Hierarchical set-point selection (paper Fig. 2 "Hierarchical Set-Point Selection" block), for one robot.

Decides between attraction to the node and avoidance of one body, and for avoidance the direction s
and phase of Algorithm 2. The paper only says that hindering obstacles trigger avoidance of "the
closest obstacle" [P]; every other rule here is ours [X] (paper_spec sections 7 and 10,
docs/reference_controller.md). Compiled functions (numba, `formation_env.sim.jit`), callable from
Python as they are. Robot frame (robot at the origin, heading +x); lengths in m, speeds in m/s,
times in s; vectors are (x, y) tuples; the K candidate bodies (observed obstacles, then observed
robots) are one array (K,) of `BODY` records.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ...sim.jit import jit
from .limit_cycle import avoidance_direction, cycle_radius, influence_radius, obstacle_frame
from .vectors import length


# One candidate body of one robot, robot frame: x, y (m) centre, radius (m), vx, vy (m/s) velocity,
# mask (the slot holds a body), robot (the body is a robot); then what selection derives: r_i (m)
# influence radius, considered (may be avoided), group (lowest slot of the body's cluster). One
# array (K,) of BODY, read as bodies[j].x, costs one reference count per call, not ten; np.record
# elements keep the attribute access in plain Python (NUMBA_DISABLE_JIT=1).
BODY = np.dtype((np.record, [("x", np.float64), ("y", np.float64), ("radius", np.float64), ("vx", np.float64),
                             ("vy", np.float64), ("r_i", np.float64), ("group", np.int64), ("mask", np.bool_),
                             ("robot", np.bool_), ("considered", np.bool_)]), align=True)


class Selection(NamedTuple):
    """One period's choice for one robot; in attraction the avoided body's fields are -1, 0 or False."""

    avoiding: bool
    body: int  # slot of the avoided body
    s: int  # +1 CW, -1 CCW
    repulsive: bool  # phase of Algorithm 2
    r_c: float  # m, cycle radius
    r_i: float  # m, influence radius
    body_xy: tuple  # m, of the avoided body
    body_vel: tuple  # m/s, of the avoided body
    body_is_robot: bool
    target: tuple  # m, the node after the shadow rule
    shadowed: bool  # the target is the shadow point (at rest)
    held: bool  # chatter hold active
    switched: bool  # controller or body changed (`record_switch`)


@jit
def segment_hits_disk(q, centre, radius):
    """Whether the closed segment from the robot (origin) to q meets the closed disk (centre,
    radius m). Its closest point is t* q with t* = clip(O.q / |q|^2, 0, 1); for q = 0 this is a
    point-in-disk test."""
    qx, qy = q
    cx, cy = centre
    len2 = qx * qx + qy * qy
    t = min(max((cx * qx + cy * qy) / (len2 if len2 > 0.0 else 1.0), 0.0), 1.0)
    gx, gy = t * qx - cx, t * qy - cy
    return gx * gx + gy * gy <= radius * radius


@jit
def group_obstacles(bodies, r_robot, delta):
    """Label every slot with the lowest slot of its group (bodies.group): static obstacles whose
    circles of influence overlap, transitively; robots and empty slots are alone. Returns
    whether any two overlap."""
    k = len(bodies)
    for j in range(k):
        bodies[j].group = j
    linked = False
    for a in range(k):
        for b in range(a + 1, k):
            p, q = bodies[a], bodies[b]
            if not (p.mask and q.mask) or p.robot or q.robot:
                continue
            dx, dy = q.x - p.x, q.y - p.y
            reach = influence_radius(p.radius, r_robot, delta) + influence_radius(q.radius, r_robot, delta)
            if dx * dx + dy * dy < reach * reach:  # their circles of influence overlap
                linked = True
                lo, hi = min(p.group, q.group), max(p.group, q.group)
                for j in range(k):  # a group's label stays its lowest member
                    if bodies[j].group == hi:
                        bodies[j].group = lo
    return linked


@jit
def enclosing_circle(bodies, leader):
    """Centre (m), radius (m) and mean velocity (m/s) of the circle that encloses the group of slot
    `leader` [X]: centred at the middle of the group's widest pair (the extreme points of the two
    circles along their centre line), radius the smallest one enclosing every member from there.
    Exact for two obstacles; for more it is conservative, up to ~1.5 times the minimal radius."""
    best, pa, pb = -math.inf, leader, leader
    for a in range(len(bodies)):
        for b in range(len(bodies)):
            if bodies[a].group == leader and bodies[b].group == leader:
                p, q = bodies[a], bodies[b]
                span = length((q.x - p.x, q.y - p.y)) + p.radius + q.radius
                if span > best:
                    best, pa, pb = span, a, b
    a, b = bodies[pa], bodies[pb]
    d_ab = length((b.x - a.x, b.y - a.y))
    ux, uy = ((b.x - a.x) / d_ab, (b.y - a.y) / d_ab) if d_ab > 0.0 else (0.0, 0.0)
    cx = 0.5 * ((a.x - a.radius * ux) + (b.x + b.radius * ux))
    cy = 0.5 * ((a.y - a.radius * uy) + (b.y + b.radius * uy))
    radius, vx, vy, count = -math.inf, 0.0, 0.0, 0
    for j in range(len(bodies)):
        if bodies[j].group == leader:
            radius = max(radius, length((bodies[j].x - cx, bodies[j].y - cy)) + bodies[j].radius)
            vx, vy, count = vx + bodies[j].vx, vy + bodies[j].vy, count + 1
    return (cx, cy), radius, (vx / count, vy / count)


@jit
def cluster_obstacles(bodies, r_robot, delta, passes):
    """Merge static obstacles the robot cannot pass between into one enclosing circle [X], in place:
    those whose circles of radius R_O + r_robot + delta overlap; r_robot (m) own radius, delta (m)
    the least margin a gap must leave on each side (`pass_margin`, narrower than the safety margin:
    wider gaps are `narrow_passages`). Avoiding two such obstacles one at a time switches between two limit
    cycles (oscillations, dead ends: the "conflicting situations" of Adouane 2009, whose rules were
    not available). Each group becomes a virtual obstacle (`enclosing_circle`) in the slot of its
    lowest member, the others are masked out; `passes` repeat the merge, since a virtual obstacle
    can overlap a further one. Robots are never merged."""
    for _ in range(passes):
        if not group_obstacles(bodies, r_robot, delta):
            return
        for k in range(len(bodies)):
            members = 0
            for j in range(k, len(bodies)):
                members += bodies[j].group == k
            if members > 1:  # k leads a group: its lowest member, so the others come after it
                (cx, cy), radius, (vx, vy) = enclosing_circle(bodies, k)
                bodies[k].x, bodies[k].y, bodies[k].radius, bodies[k].vx, bodies[k].vy = cx, cy, radius, vx, vy
                for j in range(k + 1, len(bodies)):
                    bodies[j].mask = bodies[j].mask and bodies[j].group != k


@jit
def candidates(bodies, r_robot, delta, robot_range, avoid_robots):
    """Influence radii R_I = R_O + R_R + Delta [P] (bodies.r_i, m) and which bodies may be avoided
    (bodies.considered): every observed obstacle, and other robots as circles of their radius [P]
    only within R_I + robot_range (m) [X], if avoid_robots."""
    for j in range(len(bodies)):
        r_i = influence_radius(bodies[j].radius, r_robot, delta)
        bodies[j].r_i = r_i
        near = avoid_robots and length((bodies[j].x, bodies[j].y)) < r_i + robot_range
        bodies[j].considered = bodies[j].mask and (not bodies[j].robot or near)


@jit
def narrow_passages(bodies, r_robot, delta):
    """Shrink the margin of two static obstacles whose circles of influence overlap although the
    robot fits between them [X]: each keeps R_I = R_O + R_R + Delta' with Delta' = gap / 2 - R_R,
    so that the circles touch in the middle of the gap instead of closing it. (Obstacles whose
    gap is narrower than 2 (R_R + pass_margin) were merged into one by the clustering.) Without
    it a 20 cm gap, 7 cm wider than the robot, reads as a wall and the robot goes round the lot."""
    for a in range(len(bodies)):
        for b in range(a + 1, len(bodies)):
            p, q = bodies[a], bodies[b]
            if p.considered and q.considered and not (p.robot or q.robot):
                dx, dy, reach = q.x - p.x, q.y - p.y, p.radius + q.radius + 2.0 * (r_robot + delta)
                if dx * dx + dy * dy < reach * reach:  # the square root only for the few close pairs
                    half = 0.5 * (length((dx, dy)) - p.radius - q.radius)
                    p.r_i = min(p.r_i, p.radius + half)
                    q.r_i = min(q.r_i, q.radius + half)


@jit
def shadow_target(target, bodies, xi):
    """Move a node that lies inside a considered static circle of influence to that circle's rim
    [X]: (target m, shadowed bool). Otherwise the segment robot -> node can never clear the disk and
    the robot orbits forever. The shadow point O + (R_I + xi) (p_T - O)/|p_T - O| is at rest (the
    robot waits there until the real node leaves the circle); the deepest containing circle wins."""
    deepest, k = 0.0, -1
    for j in range(len(bodies)):
        if bodies[j].considered and not bodies[j].robot:
            depth = bodies[j].r_i - length((target[0] - bodies[j].x, target[1] - bodies[j].y))
            if depth > deepest:
                deepest, k = depth, j
    if k < 0:
        return target, False
    ox, oy = target[0] - bodies[k].x, target[1] - bodies[k].y
    norm = length((ox, oy))
    # A node exactly on the centre has no outward direction: any unit vector does, +x here.
    ux, uy = (ox / norm, oy / norm) if norm > 0.0 else (1.0, 0.0)
    rim = bodies[k].r_i + xi
    return (bodies[k].x + rim * ux, bodies[k].y + rim * uy), True


@jit
def closest_hindering(target, bodies, current, margin, ignore_behind):
    """The closest hindering body [P "the closest obstacle"]: slot, or -1 when none hinders.

    A considered body hinders when the segment robot -> target meets its circle of influence
    [R: Adouane's rule as recalled]; a robot inside the circle is always hindered, except [X, if
    ignore_behind] by another robot behind it (x <= 0: the robot frame's heading is +x): of two
    robots that meet, the one behind gives way (both would otherwise swerve). Closest means by distance to
    the circle of influence, ties to the lower slot; [X] the body avoided last period (slot
    current, -1: none) keeps the place unless another is closer by more than margin (m), so two
    neighbouring bodies do not take turns."""
    best, k = math.inf, -1
    for j in range(len(bodies)):
        body = bodies[j]
        behind = ignore_behind and body.robot and body.x <= 0.0
        if body.considered and not behind and segment_hits_disk(target, (body.x, body.y), body.r_i):
            clearance = length((body.x, body.y)) - body.r_i - (margin if j == current else 0.0)
            if clearance < best:
                best, k = clearance, j
    return k


@jit
def match_body(predicted, is_robot, bodies, tolerance):
    """Slot of the considered body nearest to where the avoided one should be now (predicted, m),
    -1 if no body of the same kind lies within tolerance (m) [X]. Observation slots are sorted by
    distance and change order as the robot moves, so identity is kept by position, not slot."""
    best, k = math.inf, -1
    for j in range(len(bodies)):
        if bodies[j].considered and bodies[j].robot == is_robot:
            d = length((bodies[j].x - predicted[0], bodies[j].y - predicted[1]))
            if d < best:
                best, k = d, j
    return k if best <= tolerance else -1


@jit
def record_switch(times, now, window, hold, hold_until):
    """Chatter guard [X]: push the switch at time now (s) into the history times (C,) s, newest
    first, in place; when the C-th newest switch lies within window (s) (more than C - 1 within
    it), the current body is held for hold (s). Returns the new end of the hold (s)."""
    for c in range(len(times) - 1, 0, -1):
        times[c] = times[c - 1]
    times[0] = now
    return now + hold if now - times[-1] <= window else hold_until


@jit
def select(target, has_node, r_robot, bodies, blocker, past, g):
    """One period of set-point selection for one robot: a `Selection`. target (m) the node, has_node
    (bool); r_robot (m) own radius; bodies (K,) `BODY` as observed (the clustering rewrites them);
    blocker the slot of a body that holds the robot still through the speed barrier (-1: none);
    past (`driver.Past`) the previous period's choice in the current frame; g `Gains`.

    Rules, in order: (1) [X] clusters of static obstacles the robot cannot pass between (gap < 2
    (R_R + pass_margin)) become one; (2) robots count as obstacles only within R_I + robot_range,
    [X] narrow passages keep their middle free (`narrow_passages`); (3) [X] a node inside a static circle of influence is
    shadowed onto its rim; (4)-(5) the closest hindering body is avoided [P], none -> attraction [P], [X] unless a body holds
    the robot still through the speed barrier: that one is avoided;
    (6) [X] chatter guard: after more than `chatter_switches` switches within `chatter_window` s the
    current body is kept for `chatter_hold` s while it is still observed; (7) direction s of
    Algorithm 2, chosen afresh every period [P]; (8) phase and R_c of Algorithm 2."""
    if g.clusters:
        cluster_obstacles(bodies, r_robot, g.pass_margin, g.passes)
    candidates(bodies, r_robot, g.delta, g.robot_range, g.avoid_robots)
    if g.pass_margin < g.delta:
        narrow_passages(bodies, r_robot, g.delta)
    shadowed = False
    if g.shadow:
        target, shadowed = shadow_target(target, bodies, g.xi)
    matched = match_body(past.body_xy, past.body_is_robot, bodies, g.match_tolerance) if past.avoiding else -1
    closest = closest_hindering(target, bodies, matched, g.switch_margin, g.ignore_behind) if has_node else -1
    held = g.chatter_guard and has_node and matched >= 0 and past.time < past.hold_until
    k = matched if held else closest
    if has_node and blocker >= 0:  # [X] a body that stops the robot is the one to go round
        k = bodies[blocker].group if g.clusters and not bodies[blocker].robot else blocker
    avoiding = k >= 0
    body_xy, body_vel, r_i, is_robot = (0.0, 0.0), (0.0, 0.0), 0.0, False
    if avoiding:
        body_xy, body_vel = (bodies[k].x, bodies[k].y), (bodies[k].vx, bodies[k].vy)
        r_i, is_robot = bodies[k].r_i, bodies[k].robot
    x_o, y_o = obstacle_frame((-body_xy[0], -body_xy[1]), (target[0] - body_xy[0], target[1] - body_xy[1]))
    same = avoiding and k == matched
    r_c, repulsive = cycle_radius(r_i, x_o, g.xi)
    s = avoidance_direction(y_o) if avoiding else 0  # [P] Algorithm 2, every period
    switched = avoiding != past.avoiding or (avoiding and not same)
    return Selection(avoiding=avoiding, body=k, s=s, repulsive=repulsive and avoiding, r_c=r_c if avoiding else 0.0,
                     r_i=r_i, body_xy=body_xy, body_vel=body_vel, body_is_robot=is_robot, target=target,
                     shadowed=shadowed and has_node, held=held, switched=switched)
