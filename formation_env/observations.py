"""Observation layout: one flat float32 vector per robot, every field in the robot's own frame.

The robot frame has its origin at the robot centre and its x axis along the robot heading.
`ObservationLayout.fields()` is the single source of the table in docs/observations.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import kernels
from .world import as_complex

# (name, unit, description) of the fixed head of the vector.
HEAD = (
    ("speed", "m/s", "own linear speed v commanded last step"),
    ("turn_rate", "rad/s", "own turn rate omega commanded last step"),
    ("radius", "m", "own body radius"),
    ("progress", "1", "episode time / (max_cycles * dt), in [0, 1]"),
    ("has_node", "1", "1 if a node is assigned, else 0 (then the node fields are 0)"),
    ("node_index", "1", "index of the assigned node, -1 if none"),
    ("node_x", "m", "assigned node position, robot frame"),
    ("node_y", "m", "assigned node position, robot frame"),
    ("node_cos", "1", "cos of node heading minus own heading"),
    ("node_sin", "1", "sin of node heading minus own heading"),
    ("node_vx", "m/s", "assigned node velocity (world velocity rotated into the robot frame)"),
    ("node_vy", "m/s", "assigned node velocity, robot frame"),
)
# Per-neighbour block, repeated for the K nearest obstacles then the K nearest robots.
NEIGHBOUR = (
    ("mask", "1", "1 if this slot holds a body, 0 for padding (then all its fields are 0)"),
    ("x", "m", "centre position, robot frame"),
    ("y", "m", "centre position, robot frame"),
    ("radius", "m", "body radius"),
    ("vx", "m/s", "velocity (world velocity rotated into the robot frame)"),
    ("vy", "m/s", "velocity, robot frame"),
)


@dataclass(frozen=True)
class ObservationLayout:
    """Sizes of the per-robot observation: the head, then `obstacles` nearest obstacles and
    `robots` nearest other robots, each nearest-first by surface gap."""

    obstacles: int
    robots: int

    @property
    def size(self):
        """Length of one robot's observation vector."""
        return len(HEAD) + len(NEIGHBOUR) * (self.obstacles + self.robots)

    @property
    def obstacle_slice(self):
        """Slice of the obstacle blocks; reshape to (obstacles, 6)."""
        start = len(HEAD)
        return slice(start, start + len(NEIGHBOUR) * self.obstacles)

    @property
    def robot_slice(self):
        """Slice of the robot blocks; reshape to (robots, 6)."""
        start = self.obstacle_slice.stop
        return slice(start, start + len(NEIGHBOUR) * self.robots)

    def fields(self):
        """[(index, name, unit, description)] for every entry of the vector."""
        rows = [(name, unit, desc) for name, unit, desc in HEAD]
        for kind, count in (("obstacle", self.obstacles), ("robot", self.robots)):
            for k in range(count):
                rows += [(f"{kind}{k}_{name}", unit, desc) for name, unit, desc in NEIGHBOUR]
        return [(i, *row) for i, row in enumerate(rows)]

    def index(self, name):
        """Position of the head field `name` in the vector."""
        return [n for n, _, _ in HEAD].index(name)

    def build(self, sim):
        """Observations (B, N, size) float32 of `sim` (a Simulation); zero rows for absent slots.

        The numpy path reuses the world's pairwise geometry of this step (batch-last, complex
        positions); the kernel recomputes the few lengths it needs.
        Rotations into a robot's frame are spelled out in real arithmetic (`_rotate`), not as
        a complex multiplication, whose SIMD rounding numpy chooses per CPU: the compiled
        kernel (kernels.observe, used when numba is installed) then gives the same bits.
        Values are computed in float64 and rounded once, when written into the float32 output.
        """
        wd = sim.world
        b, n = wd.active.shape
        observed = sim.observed
        if kernels.enabled:  # the kernel writes every entry
            out = np.empty((b, n, self.size), np.float32)
            kernels.observe(out, wd.pose, wd.velocity, wd.radius, wd.active, sim.step_count, sim.max_cycles,
                            sim.assigned, sim.node_pos,
                            sim.node_vel, sim.node_dir, self.obstacles, self.obstacle_slice.start, wd.obstacle_pos,
                            wd.obstacle_vel, wd.obstacle_radius, wd.obstacle_mask, self.robots, self.robot_slice.start,
                            observed, batch=(b, n))
            return out
        progress = np.minimum(sim.step_count / sim.max_cycles, 1.0)
        out = np.zeros((b, n, self.size), np.float32)
        th = np.ascontiguousarray(wd.pose[..., 2].T)  # (N, B)
        c, s = np.cos(th), np.sin(th)
        a = sim.assigned.T
        # Assigned node of every robot, gathered from the (B, K) node arrays (node 0 when none).
        node = np.maximum(a, 0) + np.arange(b) * sim.node_pos.shape[1]
        # cos and sin of node heading minus own heading: the node's direction, robot frame
        cos_rel, sin_rel = _rotate(sim.node_dir[..., 0].ravel()[node], sim.node_dir[..., 1].ravel()[node], c, s)
        g = wd.geometry()
        sums = wd.masked_sums()
        # a robot's world velocity is v (cos theta, sin theta)
        robot_vel = np.empty((n, b), complex)
        robot_vel.real, robot_vel.imag = wd.velocity[..., 0].T * c, wd.velocity[..., 0].T * s
        obstacle_vel = as_complex(wd.obstacle_vel).T  # (M, B)
        out[..., 0] = wd.velocity[..., 0]
        out[..., 1] = wd.velocity[..., 1]
        out[..., 2] = wd.radius
        out[..., 3] = progress[:, None]
        has = a >= 0
        d = as_complex(sim.node_pos).ravel()[node] - g.z
        v = as_complex(sim.node_vel).ravel()[node]
        out[..., 4] = has.T
        out[..., 5] = sim.assigned  # -1 without a node
        everyone = has.all()
        head = (*_rotate(d.real, d.imag, c, s), cos_rel, sin_rel, *_rotate(v.real, v.imag, c, s))
        for col, val in enumerate(head, start=6):
            out[..., col] = (val if everyone else val * has).T

        turn = np.empty((n, b), complex)  # (cos, sin) of each robot, gathered as one array
        turn.real, turn.imag = c, s
        if self.obstacles and wd.obstacle_mask.shape[1]:
            self._neighbours(out[..., self.obstacle_slice], self.obstacles, turn, g.ro_dist - sums["seen_ro"],
                             g.ro, obstacle_vel, wd.obstacle_radius.T, sums["seen_ro_mask"], sim.__dict__, "_order_obstacles")
        if self.robots and n > 1:
            self._neighbours(out[..., self.robot_slice], self.robots, turn, g.rr_dist - sums["seen_rr"],
                             g.rr, robot_vel, wd.radius.T, sums["seen_rr_mask"], sim.__dict__, "_order_robots")
        if not observed.all():
            out *= observed[..., None]
        return out

    @staticmethod
    def _neighbours(dest, count, turn, gap, offset, vel, radius, mask, memo=None, key=None):
        """Fill dest (B, N, count*6) with the `count` nearest bodies per robot.

        Batch-last inputs, robot i, body j, world b: turn (N, B) complex cos + i sin of
        theta_i; gap (N, J, B) m surface gap (+inf for bodies i does not see); offset (N, J, B)
        complex robot - body position; vel (J, B) complex body velocity and radius (J, B) m,
        both in the world frame; mask (1 or N, J, B) bool, what robot i sees.

        Only the chosen (i, j, b) are gathered (flat indices), then rotated into robot i's frame
        with the same flat-gathered (cos, sin), so no operation broadcasts over a short axis.
        `memo[key]` keeps the last order between steps (see `_nearest_first`).
        """
        n, m, b = gap.shape
        k = min(count, m)
        order = _nearest_first(gap, k, memo, key)
        world, robot = _bases(n, m, b, k)
        body = order * b + world  # (B, N, k) flat index into (J, B) arrays
        pair = body + robot * m  # flat index into (N, J, B) arrays
        valid = (mask.ravel()[pair] if mask.shape[0] > 1 else mask.ravel()[body])
        cs = turn.ravel()[robot + world]
        c, s = cs.real, cs.imag
        o = offset.ravel()[pair]  # robot - body
        x, y = _rotate(-o.real, -o.imag, c, s)
        w = np.ascontiguousarray(vel).ravel()[body]
        wx, wy = _rotate(w.real, w.imag, c, s)
        rad = np.ascontiguousarray(radius).ravel()[body]
        block = dest[..., : k * len(NEIGHBOUR)].reshape(b, n, k, len(NEIGHBOUR))
        block[..., 0] = valid
        everyone = valid.all()  # slots past the last body seen are zero padding
        for col, val in enumerate((x, y, rad, wx, wy), start=1):
            block[..., col] = val if everyone else val * valid


def _rotate(x, y, c, s):
    """World-frame vectors (x, y) in the frame of a robot with heading (cos, sin) = (c, s):
    (x c + y s, y c - x s); any broadcastable shapes. the observation kernel computes the same products
    and sums."""
    return x * c + y * s, y * c - x * s


_REUSE_ORDER_FROM = 3  # bodies per row from which checking the last order beats sorting again


def _nearest_first(gap, k, memo=None, key=None):
    """Indices (B, N, k) of the k smallest gaps over bodies j of gap (N, J, B) (robot i, body
    j, world b), nearest first, ties to the lower index: exactly
    np.argsort(gap.transpose(2, 0, 1), kind="stable")[..., :k].

    Neighbours change order rarely from one step to the next, so with a `memo` dict the last
    answer is kept under `key` and checked instead: it is still the answer for a row when its
    k gaps still increase in that order (equal gaps with increasing index) and every other
    body's gap is larger than the k-th one's (no more than k gaps are <= the k-th). Only the
    rows that fail (ties at the k-th included, to stay on the safe side) are sorted again.
    Used from _REUSE_ORDER_FROM bodies per row, below which sorting is as cheap as checking.
    """
    n, j, b = gap.shape
    last = None if memo is None else memo.get(key)
    if j < _REUSE_ORDER_FROM or last is None or last.shape != (b, n, k):
        order = np.argsort(np.ascontiguousarray(gap.transpose(2, 0, 1)), axis=-1, kind="stable")[..., :k]
        order = np.ascontiguousarray(order)
        if memo is not None and j >= _REUSE_ORDER_FROM:
            memo[key] = order
        return order
    world, robot = _bases(n, j, b, k)
    where = last * b + world + robot * j  # (B, N, k) flat index of the kept (i, j, b)
    seen = gap.ravel()[where]  # the kept gaps, in the kept order
    # Flat 1-D passes (long inner loops): position p is row p // k, slot p % k.
    s, kept = seen.reshape(-1), last.reshape(-1)
    later, earlier = s[1:], s[:-1]
    ok = (later > earlier) | ((later == earlier) & (kept[1:] > kept[:-1]))
    bad = np.zeros(b * n, bool)
    bad[np.flatnonzero(~ok & _same_row(b * n, k)) // k] = True
    if j > k:
        # Every body left out comes strictly after the k-th kept one: with the kept k in order,
        # exactly k gaps are <= the k-th (a tie makes more, and the row is sorted again).
        kth = np.ascontiguousarray(seen[..., -1].T)[:, None, :]  # (N, 1, B)
        bad |= (np.count_nonzero(gap <= kth, axis=1) != k).T.ravel()
    if bad.any():
        redo = np.flatnonzero(bad)
        w, i = np.divmod(redo, n)
        last.reshape(-1, k)[redo] = np.argsort(gap[i, :, w], axis=-1, kind="stable")[:, :k]
    return last


@lru_cache(maxsize=16)
def _same_row(rows, k):
    """For rows of k values laid flat: whether each neighbouring pair is in the same row."""
    inner = (np.arange(rows * k - 1) % k) != k - 1
    inner.flags.writeable = False
    return inner


@lru_cache(maxsize=16)
def _bases(n, m, b, k):
    """(B, N, k) int constants: the world index b, and i * B (so i * B + b indexes (N, B))."""
    world = np.ascontiguousarray(np.broadcast_to(np.arange(b)[:, None, None], (b, n, k)))
    robot = np.ascontiguousarray(np.broadcast_to(np.arange(n)[None, :, None] * b, (b, n, k)))
    world.flags.writeable = robot.flags.writeable = False
    return world, robot


def state_vector(sim):
    """Global state (B, S) float32 for centralized critics, world frame: per robot slot
    (present, x, y, cos theta, sin theta, v, omega), per node (exists, x, y, vx, vy), main target
    (x, y, cos theta, sin theta, v, omega), per obstacle (exists, x, y, radius, vx, vy), progress."""
    wd = sim.world
    b = wd.active.shape[0]
    th = wd.pose[..., 2]
    robots = np.stack([sim.present, wd.pose[..., 0], wd.pose[..., 1], np.cos(th), np.sin(th),
                       wd.velocity[..., 0], wd.velocity[..., 1]], -1) * sim.present[..., None]
    nodes = np.concatenate([sim.node_mask[..., None], sim.node_pos, sim.node_vel], -1) * sim.node_mask[..., None]
    t = sim.target
    target = np.stack([t[:, 0], t[:, 1], np.cos(t[:, 2]), np.sin(t[:, 2]), t[:, 3], t[:, 4]], -1)
    obst = np.concatenate([wd.obstacle_mask[..., None], wd.obstacle_pos, wd.obstacle_radius[..., None],
                           wd.obstacle_vel], -1) * wd.obstacle_mask[..., None]
    progress = np.minimum(sim.step_count / sim.max_cycles, 1.0)[:, None]
    parts = [robots.reshape(b, -1), nodes.reshape(b, -1), target, obst.reshape(b, -1), progress]
    return np.concatenate(parts, -1).astype(np.float32)


def state_size(dims):
    """Length of `state_vector` for scenario dims (N, M, K, F, W)."""
    n, m, k = dims[:3]
    return 7 * n + 5 * k + 6 + 6 * m + 1
