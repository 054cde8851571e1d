"""Hierarchical set-point selection (paper Fig. 2 "Hierarchical Set-Point Selection" block).

Decides, per robot, between attraction to the node and avoidance of one obstacle, and for
avoidance the direction s and phase of Algorithm 2. The paper only says that hindering
obstacles trigger avoidance of "the closest obstacle"; every other rule here is ours [X]
(paper_spec sections 7 and 10) and documented in docs/reference_controller.md.

Everything is expressed in the robot frame: the robot sits at the origin. Shapes: (B, N) per
robot, (B, N, M) per robot and candidate body (the observed obstacles then the observed
robots), vectors with a trailing axis of 2. Lengths in m, speeds in m/s, times in s.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .limit_cycle import avoidance_direction, cycle_radius, influence_radius, obstacle_frame
from .vectors import dot, norm


class Bodies(NamedTuple):
    """Candidate obstacles around each robot, robot frame. xy (B,N,M,2) m, radius (B,N,M) m,
    vel (B,N,M,2) m/s, mask (B,N,M) bool (slot holds a body), is_robot (B,N,M) bool."""

    xy: np.ndarray
    radius: np.ndarray
    vel: np.ndarray
    mask: np.ndarray
    is_robot: np.ndarray


class Memory(NamedTuple):
    """What selection needs from the previous period, already moved into the current robot frame.

    avoiding (B,N) bool; body_xy (B,N,2) m predicted centre of the body avoided last period;
    body_is_robot (B,N) bool; r_i (B,N) m its influence radius; s (B,N) int direction;
    switch_times (B,N,C) s times of the last C controller switches (-inf when none);
    hold_until (B,N) s end of a chatter hold; time (B,N) s now.
    """

    avoiding: np.ndarray
    body_xy: np.ndarray
    body_is_robot: np.ndarray
    r_i: np.ndarray
    s: np.ndarray
    switch_times: np.ndarray
    hold_until: np.ndarray
    time: np.ndarray

    @classmethod
    def fresh(cls, shape, history):
        """Memory of robots that have just appeared: attraction, nothing latched, no switches."""
        return cls(
            avoiding=np.zeros(shape, bool),
            body_xy=np.zeros(shape + (2,)),
            body_is_robot=np.zeros(shape, bool),
            r_i=np.zeros(shape),
            s=np.zeros(shape, np.int64),
            switch_times=np.full(shape + (history,), -np.inf),
            hold_until=np.full(shape, -np.inf),
            time=np.zeros(shape),
        )


class Selection(NamedTuple):
    """Result per robot (B, N): avoiding bool; body int index into the M candidates (-1 in
    attraction); s int (+1 CW, -1 CCW, 0 in attraction); repulsive bool; r_c, r_i (m);
    body_xy (B,N,2) m, body_vel (B,N,2) m/s, body_is_robot bool of the avoided body; target_xy
    (B,N,2) m after the shadow rule, shadowed bool (the shadow point is at rest); held bool (chatter
    hold active); switched bool (controller or obstacle changed); switch_times, hold_until as
    in `Memory`."""

    avoiding: np.ndarray
    body: np.ndarray
    s: np.ndarray
    repulsive: np.ndarray
    r_c: np.ndarray
    r_i: np.ndarray
    body_xy: np.ndarray
    body_vel: np.ndarray
    body_is_robot: np.ndarray
    target_xy: np.ndarray
    shadowed: np.ndarray
    held: np.ndarray
    switched: np.ndarray
    switch_times: np.ndarray
    hold_until: np.ndarray


def segment_hits_disk(p, q, centre, radius):
    """Whether the closed segment [p, q] meets the closed disk (centre, radius): bool (...).

    p, q, centre (..., 2) m broadcast together, radius (...) m. The closest point of the
    segment is p + t* (q - p) with t* = clip((O - p).(q - p) / |q - p|^2, 0, 1); a point segment
    (p = q) reduces to a point-in-disk test.
    """
    pq = q - p
    len2 = dot(pq, pq)
    t = np.clip(dot(centre - p, pq) / np.where(len2 > 0.0, len2, 1.0), 0.0, 1.0)
    closest = p + t[..., None] * pq
    gap = closest - centre
    return dot(gap, gap) <= np.square(radius)


def cluster_obstacles(bodies, r_robot, delta, passes=2):
    """Merge static obstacles whose circles of influence overlap into one enclosing circle [X].

    Between two such obstacles the robot cannot pass with its full margin, and avoiding them
    one at a time switches between two limit cycles (oscillations, dead ends: the "conflicting
    situations" of Adouane 2009, whose rules were not available). Each connected group of
    overlapping influence circles becomes a virtual obstacle: centre at the middle of the
    group's widest pair (extreme points of the two circles along their centre line), radius
    the smallest one enclosing every member from that centre. This is exact for two obstacles;
    for more it is conservative, up to about 1.5 times the minimal radius (three equal obstacles at
    the corners of an equilateral triangle). The virtual obstacle sits
    in the slot of the group's lowest-index member; the other members are masked out. Passes
    repeat the merge, since a virtual obstacle can overlap a further one. Robots are never
    merged. Vectorized over (B, N) and over members (O(M^3) per robot, M is small).

    bodies: `Bodies` (B,N,M); r_robot (B,N) m; delta (m). Returns a new `Bodies`.
    """
    # Only slots that can hold a static obstacle take part (the observation puts robots in
    # slots of their own), which keeps the O(M^3) part to the obstacle slots.
    cols = np.flatnonzero(~bodies.is_robot.reshape(-1, bodies.is_robot.shape[-1]).all(0))
    if len(cols) < 2:
        return bodies
    vector = lambda a: a.ndim > bodies.mask.ndim  # noqa: E731  (B,N,M,2) fields
    sub = _merge(Bodies(*(a[..., cols, :] if vector(a) else a[..., cols] for a in bodies)), r_robot, delta, passes)
    out = []
    for full, part in zip(bodies, sub):
        full = np.array(full)
        if vector(full):
            full[..., cols, :] = part
        else:
            full[..., cols] = part
        out.append(full)
    return Bodies(*out)


def _merge(bodies, r_robot, delta, passes):
    """`cluster_obstacles` on the candidate slots, rows (B*N) flattened. Only rows with two
    overlapping influence circles are worked on: in any other row a pass changes nothing, and
    a row left unchanged by one pass is left unchanged by the next."""
    xy, radius, vel, mask, is_robot = bodies
    lead, m = radius.shape[:-1], radius.shape[-1]

    def rows_of(a, tail=()):
        return np.array(np.broadcast_to(a, lead + (m,) + tail)).reshape((-1, m) + tail)

    xy, vel, radius, mask, is_robot = rows_of(xy, (2,)), rows_of(vel, (2,)), rows_of(radius), rows_of(mask), rows_of(is_robot)
    r_robot = np.broadcast_to(r_robot, lead).reshape(-1)
    rows = np.arange(len(radius))
    for _ in range(passes):
        hit, new = _merge_pass(xy[rows], radius[rows], vel[rows], mask[rows], is_robot[rows], r_robot[rows], delta)
        if not len(hit):
            break
        rows = rows[hit]
        xy[rows], radius[rows], vel[rows], mask[rows] = new
    return Bodies(xy.reshape(lead + (m, 2)), radius.reshape(lead + (m,)), vel.reshape(lead + (m, 2)),
                  mask.reshape(lead + (m,)), is_robot.reshape(lead + (m,)))


def _merge_pass(xy, radius, vel, mask, is_robot, r_robot, delta):
    """One merge pass over rows (R, M): (indices of the rows that merged something, their new
    (xy, radius, vel, mask))."""
    m = radius.shape[-1]
    eye = np.eye(m, dtype=bool)
    static = mask & ~is_robot
    r_i = influence_radius(radius, r_robot[:, None], delta)
    diff = xy[:, None, :, :] - xy[:, :, None, :]  # (R,M,M,2): from member a to member b
    dist = norm(diff)
    pair = static[:, :, None] & static[:, None, :]
    adj = pair & (dist < r_i[:, :, None] + r_i[:, None, :])
    hit = np.flatnonzero((adj & ~eye).any((-1, -2)))
    if not len(hit):
        return hit, None
    xy, radius, vel, mask, static, dist, adj = xy[hit], radius[hit], vel[hit], mask[hit], static[hit], dist[hit], adj[hit]
    reach = adj | (eye & static[:, :, None])
    for _ in range(int(np.ceil(np.log2(max(m, 2))))):  # transitive closure by squaring
        reach = np.einsum("...ij,...jk->...ik", reach.astype(np.int32), reach.astype(np.int32)) > 0
    # Widest pair (a, b) inside the group of each member k: maximizes |O_a O_b| + r_a + r_b.
    span = dist + radius[:, :, None] + radius[:, None, :]
    both = reach[:, :, :, None] & reach[:, :, None, :]  # (R,k,a,b)
    flat = np.where(both, span[:, None, :, :], -np.inf).reshape(*both.shape[:-2], m * m)
    best = np.argmax(flat, axis=-1)
    a, b = best // m, best % m
    xa = np.take_along_axis(xy, a[..., None], -2)  # (R,K,2): the pair's centres per member k
    xb = np.take_along_axis(xy, b[..., None], -2)
    ra, rb = np.take_along_axis(radius, a, -1), np.take_along_axis(radius, b, -1)
    d_ab = norm(xb - xa)
    u = np.where((d_ab > 0.0)[..., None], (xb - xa) / np.where(d_ab > 0.0, d_ab, 1.0)[..., None], 0.0)
    centre = 0.5 * ((xa - ra[..., None] * u) + (xb + rb[..., None] * u))
    to_members = norm(xy[:, None, :, :] - centre[:, :, None, :])
    enclosing = np.where(reach, to_members + radius[:, None, :], -np.inf).max(-1)
    count = reach.sum(-1)
    # A running sum in member order (cumsum), which a compiled loop reproduces; einsum's order is not fixed.
    summed = np.cumsum(np.where(reach[..., None], vel[:, None, :, :], 0.0), axis=-2)[..., -1, :]
    mean_vel = summed / np.maximum(count, 1)[..., None]
    rep = np.argmax(reach, axis=-1)  # lowest-index member of each group
    grouped = static & (count > 1)
    keep = ~grouped | (rep == np.arange(m))
    return hit, (np.where(grouped[..., None], centre, xy), np.where(grouped, enclosing, radius),
                 np.where(grouped[..., None], mean_vel, vel), mask & keep)


def shadow_target(target_xy, bodies, r_i, xi):
    """Move a node that lies inside a static circle of influence to that circle's rim [X].

    Otherwise the segment robot -> node can never clear the disk and the robot orbits forever.
    The shadow point O + (R_I + xi) (p_T - O)/|p_T - O| is at rest (the robot waits there until
    the real node leaves the circle). With several containing circles the deepest one wins.
    target_xy (B,N,2) m; bodies (B,N,M); r_i (B,N,M) m. Returns (xy (B,N,2), shadowed (B,N)).
    """
    rel = target_xy[..., None, :] - bodies.xy
    dist = np.hypot(rel[..., 0], rel[..., 1])
    depth = np.where(bodies.mask & ~bodies.is_robot, r_i - dist, -np.inf)
    k = np.argmax(depth, axis=-1)[..., None]
    inside = np.take_along_axis(depth, k, -1)[..., 0] > 0.0
    centre = np.take_along_axis(bodies.xy, k[..., None], -2)[..., 0, :]
    rim = np.take_along_axis(r_i, k, -1)[..., 0] + xi
    off = target_xy - centre
    norm = np.hypot(off[..., 0], off[..., 1])
    # A node exactly on the centre has no outward direction: any unit vector does, +x here.
    unit = np.where((norm > 0.0)[..., None], off / np.where(norm > 0.0, norm, 1.0)[..., None], [1.0, 0.0])
    return np.where(inside[..., None], centre + rim[..., None] * unit, target_xy), inside


def match_body(predicted_xy, predicted_is_robot, valid, bodies, tolerance):
    """Index (B,N) of the observed body nearest to where the latched one should be now, -1 if no
    body of the same kind lies within `tolerance` (m). Observation slots are sorted by distance
    and change order as the robot moves, so identity is kept by position, not by slot."""
    rel = bodies.xy - predicted_xy[..., None, :]
    dist = np.hypot(rel[..., 0], rel[..., 1])
    ok = bodies.mask & (bodies.is_robot == predicted_is_robot[..., None]) & valid[..., None]
    dist = np.where(ok, dist, np.inf)
    k = np.argmin(dist, axis=-1)
    return np.where(np.take_along_axis(dist, k[..., None], -1)[..., 0] <= tolerance, k, -1)


def select(target_xy, has_target, bodies, r_robot, memory, params):
    """One period of set-point selection for every robot; returns a `Selection`.

    target_xy (B,N,2) m node position; has_target (B,N) bool; bodies `Bodies` (B,N,M) observed
    obstacles then robots; r_robot (B,N) m own radius; memory `Memory`; params ReferenceParams.

    Rules, in order: (1) [X] clusters of overlapping static obstacles become one; (2) robots
    count as obstacles only within R_I + robot_range; (3) [X] a node inside a static circle of
    influence is shadowed onto its rim; (4) a body hinders when the segment robot -> target
    meets its circle of influence [R: Adouane's rule as recalled]; (5) the closest hindering
    body, by distance to its circle of influence, is avoided [P: "the closest obstacle"]; no
    hindering body -> attraction [P]; (6) [X] chatter guard: after more than
    `chatter_switches` switches within `chatter_window` s the current obstacle is kept for
    `chatter_hold` s while it is still observed; (7) direction s of Algorithm 2 from y_o,
    [X] latched for the whole episode with one body and kept when the next body lies within
    keep_direction_range R_I of the previous one; (8) phase and R_c of Algorithm 2.
    """
    p = params
    if p.use_clusters:
        bodies = cluster_obstacles(bodies, r_robot, p.delta, p.cluster_passes)
    r_i = influence_radius(bodies.radius, r_robot[..., None], p.delta)
    dist = np.hypot(bodies.xy[..., 0], bodies.xy[..., 1])
    near = dist < r_i + p.robot_range
    considered = bodies.mask & np.where(bodies.is_robot, p.avoid_robots & near, True)
    if p.use_shadow_target:
        target_xy, shadowed = shadow_target(target_xy, bodies._replace(mask=considered), r_i, p.xi)
    else:
        shadowed = np.zeros(has_target.shape, bool)
    origin = np.zeros_like(target_xy)
    hind = considered & has_target[..., None] & segment_hits_disk(
        origin[..., None, :], target_xy[..., None, :], bodies.xy, r_i
    )
    clearance = np.where(hind, dist - r_i, np.inf)
    closest = np.argmin(clearance, axis=-1)
    hindered = hind.any(-1)

    matched = match_body(memory.body_xy, memory.body_is_robot, memory.avoiding, bodies._replace(mask=considered),
                         p.match_tolerance)
    held = (p.use_chatter_guard & has_target & memory.avoiding & (matched >= 0)
            & (memory.time < memory.hold_until))
    body = np.where(held, matched, np.where(hindered, closest, -1))
    avoiding = body >= 0
    k = np.clip(body, 0, None)[..., None]
    pick = lambda arr: np.take_along_axis(arr, k, -1)[..., 0]  # noqa: E731
    body_xy = np.take_along_axis(bodies.xy, k[..., None], -2)[..., 0, :]
    body_vel = np.take_along_axis(bodies.vel, k[..., None], -2)[..., 0, :]
    body_r_i = pick(r_i)
    body_is_robot = pick(bodies.is_robot) & avoiding

    x_o, y_o = obstacle_frame(-body_xy, target_xy - body_xy)
    same = avoiding & memory.avoiding & (body == matched)
    gap = body_xy - memory.body_xy
    nearby = avoiding & memory.avoiding & (np.hypot(gap[..., 0], gap[..., 1]) < p.keep_direction_range * memory.r_i)
    keep_s = p.use_latch & (same | nearby) & (memory.s != 0)
    s = np.where(avoiding, np.where(keep_s, memory.s, avoidance_direction(y_o)), 0)
    r_c, repulsive = cycle_radius(body_r_i, x_o, p.xi)
    repulsive &= avoiding

    switched = (avoiding != memory.avoiding) | (avoiding & ~same)
    times = np.where(switched[..., None],
                     np.concatenate([memory.time[..., None], memory.switch_times[..., :-1]], -1),
                     memory.switch_times)
    chatter = switched & (memory.time - times[..., -1] <= p.chatter_window)
    hold_until = np.where(chatter, memory.time + p.chatter_hold, memory.hold_until)
    return Selection(
        avoiding=avoiding, body=body, s=s, repulsive=repulsive, r_c=np.where(avoiding, r_c, 0.0),
        r_i=np.where(avoiding, body_r_i, 0.0), body_xy=body_xy, body_vel=body_vel, body_is_robot=body_is_robot,
        target_xy=target_xy, shadowed=shadowed & has_target, held=held, switched=switched,
        switch_times=times, hold_until=hold_until,
    )
