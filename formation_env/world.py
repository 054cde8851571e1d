"""Batched kinematic world: unicycle robots, circular obstacles, optional rectangular arena.

Every array is batched as (B worlds, N robot slots, ...) or (B, M obstacle slots, ...); lengths
in m, angles in rad, times in s. A slot that is empty (robot not yet joined, departed, or an
obstacle slot used only as padding) is masked out by ``active`` / ``obstacle_mask``.

Collision rule (documented in docs/architecture.md): after integrating, overlaps are projected
out (obstacles and walls are immovable, two robots share the correction equally) for a few
Jacobi passes; any robot still overlapping something is then put back to where it started the
step, which was overlap-free. Static bodies therefore never interpenetrate. A moving obstacle
pushes robots out of its way, but a robot pinned between a moving obstacle and another body
(a wall, a static obstacle) can be left overlapping it: that overlap is a contact, counted as
such. A *contact* is an attempted overlap or a gap below
``CONTACT_GAP``; a contact *event* is a contact that was not there the step before.

Performance notes (see benchmarks/README.md). The pairwise geometry of a step is computed once,
at the attempted positions, in a batch-last layout (N, N, B) / (N, M, B): numpy's inner loops
then run over the B worlds instead of over a handful of robots, which is 2-5x faster for large B.
Positions are complex numbers x + iy there, so an offset is one subtraction (lengths come from
`length`, not ``abs``: see there). A world in which nothing overlaps (the common case) skips the
projection entirely: every projection pass would leave it bit-for-bit unchanged. Only the worlds
with an overlap run the projection and the fallback, on a sub-world of just those worlds. All
geometry stays float64: the no-interpenetration guarantee is checked to 1e-9 m, far below float32
resolution at 1 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels

CONTACT_GAP = 1e-6  # m: bodies closer than this are touching
_OVERLAP_TOL = 1e-9  # m: rounding allowance when checking that nothing overlaps
_PROJECTION_PASSES = 4


def wrap_angle(a):
    """Wrap angles (rad, any shape) to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def integrate_unicycle(pose, v, omega, dt):
    """Exact unicycle motion over dt (s) at constant v (m/s), omega (rad/s).

    pose (..., 3) = (x, y, theta); v, omega broadcast to pose[..., 0]. The chord of the arc is
    v dt sin(h) / h along theta + h, h = omega dt / 2, which is exact; sin(h) / h is taken as 1
    at h = 0 (no 0/0 for straight motion).
    """
    half = 0.5 * omega * dt
    # sin(h)/h without a 0/0: h == 0 divides 0 by 1 and then adds the limit 1.
    zero = half == 0.0
    sinc = np.sin(half) / (half + zero) + zero
    chord = v * dt * sinc
    theta = pose[..., 2]
    heading = theta + half
    out = np.empty_like(pose)
    out[..., 0] = pose[..., 0] + chord * np.cos(heading)
    out[..., 1] = pose[..., 1] + chord * np.sin(heading)
    out[..., 2] = wrap_angle(theta + 2.0 * half)
    return out


def as_complex(xy):
    """Points (..., 2) m as complex x + iy (...); a zero-copy view when xy is contiguous."""
    if xy.dtype == np.float64 and xy.flags.c_contiguous:
        return xy.view(np.complex128)[..., 0]
    return xy[..., 0] + 1j * xy[..., 1]


def length(z):
    """Lengths |z| m (same shape) of complex offsets z, as sqrt(x * x + y * y).

    IEEE rounding, hence the same bits on every CPU and in the kernels: np.abs of a complex
    array runs SIMD code that numpy picks per CPU and that rounds differently from libm.
    """
    x, y = z.real, z.imag
    return np.sqrt(x * x + y * y)


def _pushes(offset, sums, robots=False):
    """Summed push (N, W) complex on each robot, and which worlds (W,) had any: for offsets
    z_i - body_j (N, J, W) complex and radius sums (N, J, W) m (-inf: pair does not count),
    each overlap depth along the unit offset. Coincident centres get a fixed normal, so the
    push is deterministic: +x from an obstacle; between robots (`robots`: body j is robot j)
    +x for the lower index and -x for the higher, so that the two come apart.

    Few pairs overlap, so only the depth test runs on every pair; the pushes are computed for
    the overlapping ones and summed per robot (bincount adds them in order of j, like a sum
    over the j axis would).
    """
    n, j, w = offset.shape
    dist = length(offset)
    hit = np.flatnonzero(sums - dist > 0.0)  # flat (i, j, w) of the overlapping pairs
    if not len(hit):
        return np.zeros(w, bool), np.zeros((n, w), complex)
    d = dist.ravel()[hit]
    push = sums.ravel()[hit] - d
    apart = d > 0.0
    robot, world = np.divmod(hit, j * w)[0], hit % w
    if robots:
        push = np.where(apart | (robot < hit // w % j), push, -push)
    step = np.where(apart, offset.ravel()[hit] * (push / np.where(apart, d, 1.0)), push)  # +-x if coincident
    at = robot * w + world  # flat (i, w)
    move = np.bincount(at, step.real, minlength=n * w) + 1j * np.bincount(at, step.imag, minlength=n * w)
    busy = np.zeros(w, bool)
    busy[world] = True
    return busy, move.reshape(n, w)


def _columns(sub, todo, width):
    """The batch-last arrays of `sub` (last axis: worlds) restricted to columns `todo`."""
    if len(todo) == width:
        return sub
    return {"rr": sub["rr"][..., todo], "ro": sub["ro"][..., todo], "oz": sub["oz"][:, todo],
            "bounds": None if sub["bounds"] is None else tuple(b[:, todo] for b in sub["bounds"]),
            "active": sub["active"][:, todo]}


def _overlapping(sub, z):
    """(N, W) bool: robot overlaps a robot, an obstacle or a wall beyond rounding, for robot
    centres z (N, W) complex and the batch-last radius sums, obstacles and bounds `sub` of
    the same worlds (see World._resolve)."""
    hit = ((sub["rr"] - length(z[:, None, :] - z[None, :, :])) > _OVERLAP_TOL).any(axis=1)
    if len(sub["oz"]):
        hit |= ((sub["ro"] - length(z[:, None, :] - sub["oz"][None, :, :])) > _OVERLAP_TOL).any(axis=1)
    if sub["bounds"] is not None:
        x_lo, x_hi, y_lo, y_hi = sub["bounds"]
        wall = np.maximum(np.maximum(x_lo - z.real, z.real - x_hi), np.maximum(y_lo - z.imag, z.imag - y_hi))
        hit |= sub["active"] & (wall > _OVERLAP_TOL)
    return hit


@dataclass
class Geometry:
    """Pairwise geometry of the robots at one set of positions, batch-last (see module notes).

    z (N, B) complex robot centres x + iy m; rr (N, N, B) complex offsets z_i - z_j, rr_dist its
    length m; ro (N, M, B) complex offsets z_i - obstacle_j, ro_dist m; rr_depth, ro_depth overlap
    depths r_i + r_j - dist m (-inf for pairs that do not count: inactive robot, padding
    obstacle, i == j); wall (N, B) deepest wall overlap m (-inf inactive or no arena).
    """

    z: np.ndarray
    rr: np.ndarray
    rr_dist: np.ndarray
    rr_depth: np.ndarray
    ro: np.ndarray
    ro_dist: np.ndarray
    ro_depth: np.ndarray
    wall: np.ndarray

    def put(self, worlds, other):
        """Overwrite worlds (indices) with `other`, the geometry of just those worlds."""
        for name in self.__dataclass_fields__:
            getattr(self, name)[..., worlds] = getattr(other, name)


@dataclass
class World:
    """The physical state of B worlds (arrays are mutated in place by `step`).

    pose (B, N, 3) m, m, rad; velocity (B, N, 2) commanded (v m/s, omega rad/s); radius (B, N) m;
    active (B, N) bool; obstacle_pos/vel (B, M, 2) m, m/s; obstacle_radius (B, M) m;
    obstacle_mask (B, M) bool; arena (B, 4) = (x_min, x_max, y_min, y_max) m, +-inf if unbounded;
    t (B,) s. touching_robot (B, N, N), touching_obstacle (B, N, M), touching_wall (B, N) bool:
    who touches whom now; touching (B, N) bool: touches anything.

    Sums of radii and wall bounds are cached: code that writes radius, obstacle_radius,
    obstacle_mask or arena outside `step` calls `invalidate()` (Simulation does on reset), and
    code that writes pose calls it too (the geometry of the current pose is cached for the
    observations). `active` may be written freely: its masks are re-derived when it changes.
    The arrays are written in place and never replaced by others (the kernels' arguments are
    cached, `kernel_state`); give new ones to a new World.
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

    def __post_init__(self):
        b, n = self.active.shape
        m = self.obstacle_mask.shape[1]
        # Batch-last contact state (the public touching_* arrays are transposed views of it).
        self._set_touching(np.zeros((n, n, b), bool), np.zeros((n, m, b), bool), np.zeros((n, b), bool))
        self._eye = np.eye(n, dtype=bool)[None]
        self.invalidate()

    @property
    def shape(self):
        """(B, N, M): worlds, robot slots, obstacle slots."""
        return (*self.active.shape, self.obstacle_mask.shape[1])

    # --- cached constants ----------------------------------------------------------------
    def invalidate(self):
        """Forget cached radius sums, wall bounds, masks and geometry (after writing arrays)."""
        self._static = None
        self._masks_for = None
        self._geometry = None

    def invalidate_geometry(self):
        """Forget the cached geometry of the current pose (after writing pose)."""
        self._geometry = None

    def _constants(self):
        """Per-episode constants: radius sums (N, N, B) and (N, M, B), wall bounds (B, N, 2), and
        `kernel_state()`."""
        if self._static is None:
            r = self.radius.T
            walls = bool(np.isfinite(self.arena).any())
            lo = self.arena[:, None, [0, 2]] + self.radius[..., None]
            hi = self.arena[:, None, [1, 3]] - self.radius[..., None]
            self._static = {
                "rr": r[:, None, :] + r[None, :, :],
                "ro": r[:, None, :] + self.obstacle_radius.T[None, :, :],
                "walls": walls, "lo": lo, "hi": hi,
                # the same bounds batch-last (N, B): x_min + r, x_max - r, y_min + r, y_max - r
                "bounds": tuple(np.ascontiguousarray(a.T) for a in (lo[..., 0], hi[..., 0], lo[..., 1], hi[..., 1])),
                "moving": bool(self.obstacle_vel.any()),
                "state": (self.pose, self.velocity, self.t, self.radius, self.active, self.obstacle_pos,
                          self.obstacle_radius, self.obstacle_mask, lo, hi, walls, _PROJECTION_PASSES, _OVERLAP_TOL,
                          CONTACT_GAP),
            }
        return self._static

    def masked_sums(self):
        """Radius sums with the pairs that do not count set to -inf, so depth = sums - dist.

        Returns a dict of batch-last arrays: "rr" (N, N, B) both robots active, i != j; "ro"
        (N, M, B) robot active, obstacle real; "seen_rr" (N, N, B) robot j active, j != i and
        "seen_ro" (N, M, B) obstacle real (what robot i observes, whether or not it is active);
        "seen_rr_mask" (N, N, B) and "seen_ro_mask" (1, M, B) the bool masks of those two.
        Recomputed only when `active` changed.
        """
        if self._masks_for is None or not np.array_equal(self._masks_for, self.active):
            c = self._constants()
            act = self.active.T  # (N, B)
            others = act[None, :, :] & ~self._eye[0][:, :, None]
            real = self.obstacle_mask.T[None, :, :]
            self._masks = {
                "rr": np.where(others & act[:, None, :], c["rr"], -np.inf),
                "ro": np.where(real & act[:, None, :], c["ro"], -np.inf),
                "seen_rr": np.where(others, c["rr"], -np.inf),
                "seen_ro": np.where(real, c["ro"], -np.inf),
                "seen_rr_mask": others,
                "seen_ro_mask": real,
            }
            self._masks_for = self.active.copy()
        return self._masks

    # --- geometry ------------------------------------------------------------------------
    def _geometry_at(self, xy, worlds=None):
        """`Geometry` of robot centres xy (B, N, 2) m, or (W, N, 2) of just `worlds` (indices)."""
        z = np.ascontiguousarray(as_complex(xy).T)  # (N, B)
        obstacles = self.obstacle_pos if worlds is None else self.obstacle_pos[worlds]
        oz = np.ascontiguousarray(as_complex(obstacles).T)  # (M, B)
        rr = z[:, None, :] - z[None, :, :]
        ro = z[:, None, :] - oz[None, :, :]
        rr_dist, ro_dist = length(rr), length(ro)
        sums = self.masked_sums()
        rr_sum, ro_sum = (sums["rr"], sums["ro"]) if worlds is None else (sums["rr"][..., worlds], sums["ro"][..., worlds])
        return Geometry(z=z, rr=rr, rr_dist=rr_dist, rr_depth=rr_sum - rr_dist,
                        ro=ro, ro_dist=ro_dist, ro_depth=ro_sum - ro_dist,
                        wall=self._wall_depth(xy, worlds).T)

    def geometry(self):
        """`Geometry` of the current pose (cached from the last step until `invalidate()`)."""
        if self._geometry is None:
            self._geometry = self._geometry_at(self.pose[..., :2])
        return self._geometry

    def _wall_depth(self, xy, worlds=None):
        """Deepest wall overlap per robot (B, N) m (negative = clear, -inf without an arena);
        xy (B, N, 2), or (W, N, 2) of just `worlds` (indices)."""
        c = self._constants()
        active = self.active if worlds is None else self.active[worlds]
        if not c["walls"]:
            return np.full(active.shape, -np.inf)
        lo, hi = (c["lo"], c["hi"]) if worlds is None else (c["lo"][worlds], c["hi"][worlds])
        depth = np.maximum(lo - xy, xy - hi).max(axis=-1)
        return np.where(active, depth, -np.inf)

    def _robot_robot(self, xy):
        """Offsets (B,N,N,2) from j to i, centre distances (B,N,N), overlap depth (B,N,N)."""
        diff = xy[:, :, None, :] - xy[:, None, :, :]
        dist = length(as_complex(np.ascontiguousarray(diff)))
        pair = self.active[:, :, None] & self.active[:, None, :] & ~self._eye
        depth = np.where(pair, self.radius[:, :, None] + self.radius[:, None, :] - dist, -np.inf)
        return diff, dist, depth

    def _robot_obstacle(self, xy):
        """Offsets (B,N,M,2) from obstacle to robot, distances (B,N,M), overlap depth (B,N,M)."""
        diff = xy[:, :, None, :] - self.obstacle_pos[:, None, :, :]
        dist = length(as_complex(np.ascontiguousarray(diff)))
        pair = self.active[:, :, None] & self.obstacle_mask[:, None, :]
        depth = np.where(pair, self.radius[:, :, None] + self.obstacle_radius[:, None, :] - dist, -np.inf)
        return diff, dist, depth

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
        """Smallest surface gaps (B, N) m: to another active robot, to an obstacle (inf if
        none), from this step's cached geometry."""
        g = self.geometry()
        gap_rr = -g.rr_depth.max(axis=1, initial=-np.inf).T
        gap_ro = -g.ro_depth.max(axis=1, initial=-np.inf).T
        return np.where(self.active, gap_rr, np.inf), np.where(self.active, gap_ro, np.inf)

    def nearest_gap(self):
        """Smallest surface gap (B, N) m of each robot to another active robot, an obstacle or
        a wall (+inf when there is none)."""
        gap_rr, gap_ro = self.min_gaps()
        return np.minimum(np.minimum(gap_rr, gap_ro), -self.geometry().wall.T)

    # --- dynamics ------------------------------------------------------------------------
    def _resolve(self, worlds, z, start):
        """Projection, then the put-back fallback, for `worlds` (indices) only, batch-last.

        z, start (N, W) complex: attempted and start centres of those worlds; returns the final
        centres (N, W). Jacobi passes push overlapping bodies apart (obstacles and walls do not
        move; two robots share the correction), then robots still overlapping go back to their
        start, as the module notes say; complex positions like the step's geometry.

        A world drops out of the passes as soon as a pass finds nothing overlapping in it: every
        later pass would leave it bit-for-bit unchanged (zero pushes, clipping inside the walls).
        """
        sums = self.masked_sums()
        const = self._constants()
        # The arrays of just these worlds, gathered once; `todo` then indexes their columns.
        sub = {"rr": sums["rr"][..., worlds], "ro": sums["ro"][..., worlds],
               "oz": np.ascontiguousarray(as_complex(self.obstacle_pos[worlds]).T),  # (M, W)
               "bounds": tuple(b[:, worlds] for b in const["bounds"]) if const["walls"] else None,
               "active": self.active[worlds].T}
        z = z.copy()
        todo = np.arange(len(worlds))  # columns of z still being projected
        for _ in range(_PROJECTION_PASSES):
            part = _columns(sub, todo, len(worlds))
            zt = z if len(todo) == len(worlds) else z[:, todo]
            busy = np.zeros(zt.shape[1], bool)
            if len(part["oz"]):  # obstacles are immovable: the robot takes the whole correction
                pushed, move = _pushes(zt[:, None, :] - part["oz"][None, :, :], part["ro"])
                zt = zt + move
                busy |= pushed
            # two robots share it equally
            pushed, move = _pushes(zt[:, None, :] - zt[None, :, :], part["rr"], robots=True)
            zt = zt + 0.5 * move
            busy |= pushed
            if part["bounds"] is not None:
                x_lo, x_hi, y_lo, y_hi = part["bounds"]
                clipped = np.clip(zt.real, x_lo, x_hi) + 1j * np.clip(zt.imag, y_lo, y_hi)
                busy |= (clipped != zt).any(axis=0)
                zt = clipped
            if len(todo) == len(worlds):
                z = zt
            else:
                z[:, todo] = zt
            todo = todo[busy]
            if not len(todo):
                return z
        # Robots of the worlds still busy that overlap beyond rounding go back to their start;
        # each round puts back at least one more robot, so this ends within N rounds. Only the
        # worlds where a robot was put back need looking at again.
        stuck = _overlapping(_columns(sub, todo, len(worlds)), z[:, todo])
        while True:
            hit = stuck.any(axis=0)
            todo, stuck = todo[hit], stuck[:, hit]
            if not len(todo):
                return z
            st = start[:, todo]
            zt = np.where(stuck, st, z[:, todo])
            z[:, todo] = zt
            stuck = _overlapping(_columns(sub, todo, len(worlds)), zt) & (zt != st)

    def step(self, controls, dt):
        """Advance every world by dt (s) under controls (B, N, 2) = (v m/s, omega rad/s).

        Inactive slots do not move. Returns the contact events that started this step, per
        robot: counts (B, N, 3) int64 of (other robots, obstacles, wall 0/1).
        """
        const = self.move_obstacles(dt)
        if kernels.enabled:
            args = self.contact_args()
            kernels.step_world(*args, np.ascontiguousarray(controls, float), dt, *const["state"], batch=self.active.shape)
            return self.kernel_stepped(args)
        start_xy = self.pose[..., :2].copy()
        live = self.active[..., None]
        moved = integrate_unicycle(self.pose, controls[..., 0], controls[..., 1], dt)
        np.copyto(self.pose, moved, where=live)
        np.copyto(self.velocity, controls, where=live)
        attempted = self._geometry_at(self.pose[..., :2])

        # A world with no overlap at all is final as is; the others are resolved on their own.
        clash = (attempted.rr_depth > 0.0).any(axis=(0, 1)) | (attempted.ro_depth > 0.0).any(axis=(0, 1))
        if const["walls"]:
            clash |= (attempted.wall > 0.0).any(axis=0)
        final = attempted
        hit = None
        if clash.any():
            worlds = np.flatnonzero(clash)
            start = np.ascontiguousarray(as_complex(start_xy[worlds]).T)
            z = self._resolve(worlds, attempted.z[:, worlds], start)
            self.pose[worlds, :, 0] = z.real.T
            self.pose[worlds, :, 1] = z.imag.T
            # Attempted overlaps count as contacts even when the projection removed them (worlds
            # without a clash have none, so the flags can be taken everywhere).
            hit = attempted.rr_depth > 0.0, attempted.ro_depth > 0.0, attempted.wall > 0.0
            if len(worlds) > len(clash) // 8:  # cheaper than scattering many worlds back
                final = self._geometry_at(self.pose[..., :2])
            else:  # the other worlds did not move: keep their geometry
                final.put(worlds, self._geometry_at(self.pose[worlds, :, :2], worlds))
        self._geometry = final
        self.t += dt
        return self._contact_events(final, hit)

    def move_obstacles(self, dt):
        """Move the obstacles dt s along their velocities (the first part of `step`); returns
        `_constants()`."""
        const = self._constants()
        if const["moving"]:  # adding 0 * dt would change nothing: skip it for static obstacles
            self.obstacle_pos += self.obstacle_vel * dt
        return const

    def kernel_state(self):
        """The world's arguments of kernels.step_world after (controls, dt): its arrays, wall
        bounds and resolution settings, the same objects from step to step (cached with the
        constants, as the arrays are written in place, never replaced)."""
        return self._constants()["state"]

    def contact_args(self):
        """kernels.step_world's first arguments: the contact flags now, rr (N, N, B), ro
        (N, M, B), rw (N, B) bool, then zeroed outputs for the new ones (the same shapes),
        touching (B, N) bool and the event counts (B, N, 3) int64. `kernel_stepped` keeps the
        outputs once the kernel ran."""
        (b, n), m = self.active.shape, self.obstacle_mask.shape[1]
        return (*self._touch, np.zeros((n, n, b), bool), np.zeros((n, m, b), bool), np.zeros((n, b), bool),
                np.zeros((b, n), bool), np.zeros((b, n, 3), np.int64))

    def kernel_stepped(self, args):
        """Keep the contact state kernels.step_world wrote into `contact_args()`' outputs;
        returns its contact event counts (B, N, 3) int64 (robots, obstacles, wall)."""
        rr, ro, rw, self.touching, counts = args[3:]
        self._geometry = None
        self._touch = rr, ro, rw  # C-contiguous as `contact_args` made them
        return counts

    def _set_touching(self, rr, ro, rw):
        """Store the batch-last contact state (N,N,B), (N,M,B), (N,B) (the touching_* properties
        view it batch-first) and `touching` (B, N), whether each robot touches anything."""
        # C-contiguous whatever the numpy path built: the kernels take them, and each layout
        # is a kernel compiled (and loaded from the disk cache) of its own.
        self._touch = tuple(np.ascontiguousarray(f) for f in (rr, ro, rw))
        self.touching = np.ascontiguousarray((rr.any(axis=1) | ro.any(axis=1) | rw).T)

    @property
    def touching_robot(self):
        """(B, N, N) bool: robot i touches robot j now (a view of the batch-last flags)."""
        return self._touch[0].transpose(2, 0, 1)

    @property
    def touching_obstacle(self):
        """(B, N, M) bool: robot i touches obstacle j now."""
        return self._touch[1].transpose(2, 0, 1)

    @property
    def touching_wall(self):
        """(B, N) bool: robot i touches a wall now."""
        return self._touch[2].T

    def _contact_events(self, g, hit=None):
        rr = g.rr_depth > -CONTACT_GAP
        ro = g.ro_depth > -CONTACT_GAP
        rw = g.wall > -CONTACT_GAP
        if hit is not None:
            rr |= hit[0]
            ro |= hit[1]
            rw |= hit[2]
        prev_rr, prev_ro, prev_rw = self._touch
        events = np.empty(self.active.shape + (3,), np.int64)
        events[..., 0] = (rr & ~prev_rr).sum(axis=1).T
        events[..., 1] = (ro & ~prev_ro).sum(axis=1).T
        events[..., 2] = (rw & ~prev_rw).T
        self._set_touching(rr, ro, rw)
        return events

    def refresh_contacts(self):
        """Re-read who touches whom (after robots appear or vanish) without counting events."""
        self._geometry = None
        g = self.geometry()
        self._set_touching(g.rr_depth > -CONTACT_GAP, g.ro_depth > -CONTACT_GAP, g.wall > -CONTACT_GAP)
