"""Batched kinematic world: unicycle robots, circular obstacles, optional rectangular arena.

Every array is batched as (B worlds, N robot slots, ...) or (B, M obstacle slots, ...); lengths
in m, angles in rad, times in s. A slot that is empty (robot not yet joined, departed, or an
obstacle slot used only as padding) is masked out by ``active`` / ``obstacle_mask``.

Collision rule (documented in docs/architecture.md): after integrating, overlaps are projected
out (obstacles and walls are immovable, two robots share the correction equally) for a few
Jacobi passes; any robot still overlapping something is then put back to where it started the
step, which was overlap-free. Static bodies therefore never interpenetrate; a moving obstacle
pushes robots out of its way. A *contact* is an attempted overlap or a gap below
``CONTACT_GAP``; a contact *event* is a contact that was not there the step before.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CONTACT_GAP = 1e-6  # m: bodies closer than this are touching
_OVERLAP_TOL = 1e-9  # m: rounding allowance when checking that nothing overlaps
_PROJECTION_PASSES = 4


def wrap_angle(a):
    """Wrap angles (rad, any shape) to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def integrate_unicycle(pose, v, omega, dt):
    """Exact unicycle motion over dt (s) at constant v (m/s), omega (rad/s).

    pose (..., 3) = (x, y, theta); v, omega broadcast to pose[..., 0]. The chord of the arc is
    v dt sinc(omega dt / 2) along theta + omega dt / 2, which is exact and has no 0/0 at omega = 0.
    """
    half = 0.5 * omega * dt
    chord = v * dt * np.sinc(half / np.pi)
    heading = pose[..., 2] + half
    out = np.empty_like(pose)
    out[..., 0] = pose[..., 0] + chord * np.cos(heading)
    out[..., 1] = pose[..., 1] + chord * np.sin(heading)
    out[..., 2] = wrap_angle(pose[..., 2] + 2.0 * half)
    return out


@dataclass
class StepContacts:
    """Contact events that started this step, per robot: counts (B, N) int."""

    robot: np.ndarray
    obstacle: np.ndarray
    wall: np.ndarray


@dataclass
class World:
    """The physical state of B worlds (arrays are mutated in place by `step`).

    pose (B, N, 3) m, m, rad; velocity (B, N, 2) commanded (v m/s, omega rad/s); radius (B, N) m;
    active (B, N) bool; obstacle_pos/vel (B, M, 2) m, m/s; obstacle_radius (B, M) m;
    obstacle_mask (B, M) bool; arena (B, 4) = (x_min, x_max, y_min, y_max) m, +-inf if unbounded;
    t (B,) s.
    """

    pose: np.ndarray
    velocity: np.ndarray
    radius: np.ndarray
    active: np.ndarray
    obstacle_pos: np.ndarray
    obstacle_vel: np.ndarray
    obstacle_radius: np.ndarray
    obstacle_mask: np.ndarray
    arena: np.ndarray
    t: np.ndarray
    touching_robot: np.ndarray = field(init=False)
    touching_obstacle: np.ndarray = field(init=False)
    touching_wall: np.ndarray = field(init=False)

    def __post_init__(self):
        b, n = self.active.shape
        m = self.obstacle_mask.shape[1]
        self.touching_robot = np.zeros((b, n, n), bool)
        self.touching_obstacle = np.zeros((b, n, m), bool)
        self.touching_wall = np.zeros((b, n), bool)
        self._eye = np.eye(n, dtype=bool)[None]

    @property
    def shape(self):
        """(B, N, M): worlds, robot slots, obstacle slots."""
        return (*self.active.shape, self.obstacle_mask.shape[1])

    # --- geometry ------------------------------------------------------------------------
    def _robot_robot(self, xy):
        """Offsets (B,N,N,2) from j to i, centre distances (B,N,N), overlap depth (B,N,N)."""
        diff = xy[:, :, None, :] - xy[:, None, :, :]
        dist = np.sqrt(np.einsum("bijk,bijk->bij", diff, diff))
        pair = self.active[:, :, None] & self.active[:, None, :] & ~self._eye
        depth = np.where(pair, self.radius[:, :, None] + self.radius[:, None, :] - dist, -np.inf)
        return diff, dist, depth

    def _robot_obstacle(self, xy):
        """Offsets (B,N,M,2) from obstacle to robot, distances (B,N,M), overlap depth (B,N,M)."""
        diff = xy[:, :, None, :] - self.obstacle_pos[:, None, :, :]
        dist = np.sqrt(np.einsum("bijk,bijk->bij", diff, diff))
        pair = self.active[:, :, None] & self.obstacle_mask[:, None, :]
        depth = np.where(pair, self.radius[:, :, None] + self.obstacle_radius[:, None, :] - dist, -np.inf)
        return diff, dist, depth

    def _wall_depth(self, xy):
        """Deepest wall overlap per robot (B, N) m (negative = clear)."""
        r = self.radius
        lo = self.arena[:, None, [0, 2]] + r[..., None] - xy
        hi = xy - (self.arena[:, None, [1, 3]] - r[..., None])
        depth = np.maximum(lo, hi).max(axis=-1)
        return np.where(self.active, depth, -np.inf)

    @staticmethod
    def _unit(diff, dist):
        # Coincident centres get a fixed +x normal so the push is deterministic.
        safe = dist > 0.0
        u = diff / np.where(safe, dist, 1.0)[..., None]
        u[..., 0] = np.where(safe, u[..., 0], 1.0)
        return u

    def overlaps(self, xy=None):
        """Per-robot flag (B, N): overlaps a robot, an obstacle or a wall beyond rounding."""
        xy = self.pose[..., :2] if xy is None else xy
        _, _, d_rr = self._robot_robot(xy)
        _, _, d_ro = self._robot_obstacle(xy)
        return (
            (d_rr > _OVERLAP_TOL).any(-1)
            | (d_ro > _OVERLAP_TOL).any(-1)
            | (self._wall_depth(xy) > _OVERLAP_TOL)
        )

    def min_gaps(self):
        """Smallest surface gaps (B, N) m: to another robot, to an obstacle (inf if none)."""
        xy = self.pose[..., :2]
        _, _, d_rr = self._robot_robot(xy)
        _, _, d_ro = self._robot_obstacle(xy)
        gap_rr = -d_rr.max(axis=-1, initial=-np.inf)
        gap_ro = -d_ro.max(axis=-1, initial=-np.inf)
        return np.where(self.active, gap_rr, np.inf), np.where(self.active, gap_ro, np.inf)

    # --- dynamics ------------------------------------------------------------------------
    def _project(self, xy):
        """Jacobi passes that push overlapping bodies apart (robots only move)."""
        for _ in range(_PROJECTION_PASSES):
            diff, dist, depth = self._robot_obstacle(xy)
            push = np.maximum(depth, 0.0)
            xy = xy + np.einsum("bnm,bnmk->bnk", push, self._unit(diff, dist))
            diff, dist, depth = self._robot_robot(xy)
            push = 0.5 * np.maximum(depth, 0.0)
            xy = xy + np.einsum("bij,bijk->bik", push, self._unit(diff, dist))
            r = self.radius[..., None]
            xy = np.clip(xy, self.arena[:, None, [0, 2]] + r, self.arena[:, None, [1, 3]] - r)
        return xy

    def step(self, controls, dt):
        """Advance every world by dt (s) under controls (B, N, 2) = (v m/s, omega rad/s).

        Inactive slots do not move. Returns the `StepContacts` that started this step.
        """
        active = self.active
        self.obstacle_pos += self.obstacle_vel * dt
        start_xy = self.pose[..., :2].copy()
        moved = integrate_unicycle(self.pose, controls[..., 0], controls[..., 1], dt)
        self.pose[active] = moved[active]
        self.velocity[active] = controls[active]
        attempted = self.pose[..., :2].copy()

        xy = self._project(attempted)
        stuck = self.overlaps(xy)
        while stuck.any():
            # Fallback: a robot the projection could not free goes back to its overlap-free start.
            # Each pass puts back at least one more robot, so this ends within N passes.
            xy[stuck] = start_xy[stuck]
            again = self.overlaps(xy) & ~np.all(xy == start_xy, axis=-1)
            if not again.any():
                break
            stuck = again
        self.pose[..., :2] = xy
        self.t += dt
        return self._contact_events(attempted)

    def _contact_events(self, attempted_xy):
        xy = self.pose[..., :2]
        rr = (self._robot_robot(xy)[2] > -CONTACT_GAP) | (self._robot_robot(attempted_xy)[2] > 0.0)
        ro = (self._robot_obstacle(xy)[2] > -CONTACT_GAP) | (
            self._robot_obstacle(attempted_xy)[2] > 0.0
        )
        rw = (self._wall_depth(xy) > -CONTACT_GAP) | (self._wall_depth(attempted_xy) > 0.0)
        events = StepContacts(
            robot=(rr & ~self.touching_robot).sum(-1),
            obstacle=(ro & ~self.touching_obstacle).sum(-1),
            wall=(rw & ~self.touching_wall).astype(np.int64),
        )
        self.touching_robot, self.touching_obstacle, self.touching_wall = rr, ro, rw
        return events

    def refresh_contacts(self):
        """Re-read who touches whom (after robots appear or vanish) without counting events."""
        xy = self.pose[..., :2]
        self.touching_robot = self._robot_robot(xy)[2] > -CONTACT_GAP
        self.touching_obstacle = self._robot_obstacle(xy)[2] > -CONTACT_GAP
        self.touching_wall = self._wall_depth(xy) > -CONTACT_GAP
