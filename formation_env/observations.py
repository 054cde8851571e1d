"""Observation layout: one flat float32 vector per robot, every field in the robot's own frame.

The robot frame has its origin at the robot centre and its x axis along the robot heading.
`ObservationLayout.fields()` is the single source of the table in docs/observations.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .world import wrap_angle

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
        """Observations (B, N, size) float32 of `sim` (a Simulation); zero rows for absent slots."""
        wd = sim.world
        b, n = wd.active.shape
        x, y, th = wd.pose[..., 0], wd.pose[..., 1], wd.pose[..., 2]
        c, s = np.cos(th), np.sin(th)

        def to_frame(vx, vy):  # world vectors (B, N, ...) into each robot's frame
            cc, ss = c.reshape(b, n, *([1] * (vx.ndim - 2))), s.reshape(b, n, *([1] * (vx.ndim - 2)))
            return cc * vx + ss * vy, -ss * vx + cc * vy

        out = np.zeros((b, n, self.size))
        out[..., 0] = wd.velocity[..., 0]
        out[..., 1] = wd.velocity[..., 1]
        out[..., 2] = wd.radius
        out[..., 3] = np.minimum(sim.step_count / sim.max_cycles, 1.0)[:, None]
        has = sim.assigned >= 0
        node = np.clip(sim.assigned, 0, None)
        bi = np.arange(b)[:, None]
        npos, nvel, nhead = sim.node_pos[bi, node], sim.node_vel[bi, node], sim.node_heading[bi, node]
        px, py = to_frame(npos[..., 0] - x, npos[..., 1] - y)
        vx, vy = to_frame(nvel[..., 0], nvel[..., 1])
        rel = wrap_angle(nhead - th)
        head = np.stack([has, np.where(has, sim.assigned, -1), px, py, np.cos(rel), np.sin(rel), vx, vy], -1)
        head[..., 2:] *= has[..., None]
        out[..., 4:12] = head
        self._neighbours(out[..., self.obstacle_slice], self.obstacles, to_frame, x, y,
                         wd.obstacle_pos, wd.obstacle_vel, wd.obstacle_radius,
                         np.broadcast_to(wd.obstacle_mask[:, None, :], (b, n, wd.obstacle_mask.shape[1])), wd.radius)
        others = wd.active[:, None, :] & ~np.eye(n, dtype=bool)[None]
        vel_world = np.stack([wd.velocity[..., 0] * c, wd.velocity[..., 0] * s], -1)
        self._neighbours(out[..., self.robot_slice], self.robots, to_frame, x, y,
                         wd.pose[..., :2], vel_world, wd.radius, others, wd.radius)
        observed = sim.present | sim.terminated
        out *= observed[..., None]
        return out.astype(np.float32)

    @staticmethod
    def _neighbours(dest, count, to_frame, x, y, pos, vel, radius, mask, own_radius):
        """Fill dest (B, N, count*6) with the `count` nearest bodies (pos (B, M, 2)) per robot."""
        if count == 0 or pos.shape[1] == 0:
            return
        b, n = x.shape
        dx = pos[:, None, :, 0] - x[..., None]
        dy = pos[:, None, :, 1] - y[..., None]
        gap = np.where(mask, np.hypot(dx, dy) - radius[:, None, :] - own_radius[..., None], np.inf)
        k = min(count, pos.shape[1])
        order = np.argsort(gap, axis=-1, kind="stable")[..., :k]
        take = lambda a: np.take_along_axis(a, order, -1)  # noqa: E731
        valid = take(mask)
        rx, ry = to_frame(take(dx), take(dy))
        vx = np.broadcast_to(vel[:, None, :, 0], dx.shape)
        vy = np.broadcast_to(vel[:, None, :, 1], dx.shape)
        wx, wy = to_frame(take(vx), take(vy))
        rad = take(np.broadcast_to(radius[:, None, :], dx.shape))
        block = np.stack([valid, rx, ry, rad, wx, wy], -1) * valid[..., None]
        dest[..., : k * len(NEIGHBOUR)] = block.reshape(b, n, k * len(NEIGHBOUR))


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
