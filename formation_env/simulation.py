"""The batched episode engine shared by the PettingZoo env and the vector env.

`Simulation` owns B worlds of one scenario as arrays and runs one step as:
scaled controls -> world physics -> main target -> events (leave, join, reshape) -> nodes ->
assignment -> observations, rewards. Adapters only validate input and reshape output.

Per-step costs are kept to what changes (benchmarks/README.md): events run only on the steps
where some world has one due (`_next_event`), the formation arrays are re-gathered only when the
formation changes, and robot-to-node distances are computed once, batch-last, and shared by the
assignment and the distance error.
"""

from __future__ import annotations

import numpy as np

from . import kernels
from .assignment import assign
from .observations import ObservationLayout
from .rewards import reward, reward_weights
from .structure import advance_target, node_offsets, node_states
from .world import World, as_complex, length

_EPS_T = 1e-9
_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))  # action dtypes the compiled scaling takes as they are
NEVER = 2**62  # step index of an event that never happens


class Simulation:
    """B worlds of `scenario` (a Scenario or RandomScenario). Arrays: (B, N, ...) robots,
    (B, K, ...) nodes; all in SI units. Call `reset(layouts)` then `step(unit_actions)`.

    After each: truncated (B,) bool, the episode reached max_cycles; done (B,) bool, truncated
    or no robot here or to come; any_done, whether some world is done (arrays read-only when
    all False). A step or reset puts new arrays in place of the last step's outputs (contacts,
    distance_error, reward, assigned, terminated, the node_* arrays) and never writes into
    them, so a caller may keep those; `observed` holds until the next step or reset."""

    def __init__(self, scenario, num_worlds=1):
        self.scenario = scenario
        self.num_worlds = num_worlds
        self.dims = scenario.dims()
        self.dt = float(scenario.dt)
        self.layout = ObservationLayout(scenario.observed_obstacles, scenario.observed_robots)
        self._obs_size = self.layout.size
        self.world = None
        self._all_worlds = np.arange(num_worlds)
        self._nobody = np.zeros((num_worlds, self.dims[0]), bool)
        self._nobody.flags.writeable = False  # `terminated` on steps without events: shared, never written
        self._no_world = np.zeros(num_worlds, bool)
        self._no_world.flags.writeable = False  # `truncated` and `done` while no world can have ended
        w = scenario.reward
        self._scale = (float(scenario.v_max), float(scenario.omega_max), bool(scenario.allow_reverse))
        self._numpy_terms = bool(w.precision or w.proximity)  # reward terms for numpy's exp and clip
        self._priority = scenario.assignment == "priority"  # the assignment the compiled stages run
        self._weights = reward_weights(w)
        self.max_cycles = scenario.cycles

    @property
    def max_cycles(self):
        """Steps after which an episode is truncated (settable; takes effect at the next step)."""
        return self._max_cycles

    @max_cycles.setter
    def max_cycles(self, value):
        sc, w, lay = self.scenario, self.scenario.reward, self.layout
        self._max_cycles = value
        self._fixed = None
        # The scalar arguments of kernels.after_events after (weights, arc), in its order.
        self._stage = (float(sc.hysteresis), float(sc.omega_max), bool(w.per_second), value, lay.obstacles,
                       lay.obstacle_slice.start, lay.robots, lay.robot_slice.start)
        if self.world is not None:
            self._until_end = value - int(self.step_count.max())  # steps before a world can truncate

    # --- episode start -------------------------------------------------------------------
    def reset(self, layouts, worlds=None):
        """Start episodes from `layouts` (one Layout per world); `worlds` selects which worlds
        (indices) to restart, all when None (layouts then has B entries)."""
        if self.world is None or worlds is None:
            self._allocate(layouts)
            worlds = np.arange(self.num_worlds)
        else:
            self._fill(layouts, np.asarray(worlds))
        w = np.asarray(worlds)
        # The last step's outputs, which a caller may hold, are replaced here, not written into.
        self.assigned, self.contacts, self.reward = self.assigned.copy(), self.contacts.copy(), self.reward.copy()
        self.terminated = self.terminated.copy()  # it may be the shared `_nobody`
        self.world.invalidate()  # new radii, obstacles, arena: drop the world's cached sums
        self.step_count[w] = 0
        self.present[w] = False
        self.departed[w] = False
        self.assigned[w] = -1
        self.world.velocity[w] = 0.0
        self._events(w)
        self.world.refresh_contacts()
        self._update_formation()
        self._update_nodes()
        self._assign(w)
        self.contacts[w] = 0
        self.terminated[w] = False
        self.observed = self.present | self.terminated
        self.reward[w] = 0.0
        self.distance_error = self._distance_error()
        self._follow = bool(self.is_waypoints.any())  # some main target steers to waypoints
        self._fixed = None  # the kernels' kept arguments hold `not _follow`
        self._until_end = self.max_cycles - int(self.step_count.max())  # steps before a world can truncate
        self._set_ends()

    def _allocate(self, layouts):
        b = self.num_worlds
        stack = {k: np.stack([getattr(l, k) for l in layouts]) for k in vars(layouts[0])}
        self.world = World(
            pose=stack["robot_pose"].copy(),
            velocity=np.zeros((b, self.dims[0], 2)),
            radius=stack["robot_radius"].copy(),
            active=np.zeros((b, self.dims[0]), bool),
            obstacle_pos=stack["obstacle_pos"].copy(),
            obstacle_vel=stack["obstacle_vel"].copy(),
            obstacle_radius=stack["obstacle_radius"].copy(),
            obstacle_mask=stack["obstacle_mask"].copy(),
            arena=stack["arena"].copy(),
            t=np.zeros(b),
        )
        self.spawn_pose = stack["robot_pose"].copy()
        self.join_step = self._to_steps(stack["join_time"])
        self.leave_step = self._to_steps(stack["leave_time"])
        self.priority = stack["priority"].astype(np.int64)
        self.target = stack["target"].copy()
        self.waypoints = stack["waypoints"].copy()
        self.waypoint_index = np.zeros(b, np.int64)
        self.is_waypoints = stack["is_waypoints"].astype(bool)
        self.max_turn_rate = stack["max_turn_rate"].astype(float)
        self.formation_step = self._to_steps(stack["formation_time"])
        self.formation_distance = stack["formation_distance"]
        self.formation_angle = stack["formation_angle"]
        self.formation_mask = stack["formation_mask"]
        self.formation_index = np.zeros(b, np.int64)
        n = self.dims[0]
        self.step_count = np.zeros(b, np.int64)
        self.present = np.zeros((b, n), bool)
        self.departed = np.zeros((b, n), bool)
        self.assigned = np.full((b, n), -1, np.int64)
        self.terminated = np.zeros((b, n), bool)
        self.reward = np.zeros((b, n))
        self.contacts = np.zeros((b, n, 3), np.int64)  # events this step: (robot, obstacle, wall)
        self._controls = np.empty((b, n, 2))  # (v m/s, omega rad/s) of the step: read only within it

    def _fill(self, layouts, worlds):
        wd = self.world
        for w, l in zip(worlds, layouts):
            wd.pose[w] = l.robot_pose
            wd.radius[w] = l.robot_radius
            wd.obstacle_pos[w], wd.obstacle_vel[w] = l.obstacle_pos, l.obstacle_vel
            wd.obstacle_radius[w], wd.obstacle_mask[w] = l.obstacle_radius, l.obstacle_mask
            wd.arena[w] = l.arena
            wd.t[w] = 0.0
            self.spawn_pose[w] = l.robot_pose
            self.join_step[w] = self._to_steps(l.join_time)
            self.leave_step[w] = self._to_steps(l.leave_time)
            self.priority[w] = l.priority
            self.target[w] = l.target
            self.waypoints[w] = l.waypoints
            self.waypoint_index[w] = 0
            self.is_waypoints[w] = l.is_waypoints
            self.max_turn_rate[w] = l.max_turn_rate
            self.formation_step[w] = self._to_steps(l.formation_time)
            self.formation_distance[w] = l.formation_distance
            self.formation_angle[w] = l.formation_angle
            self.formation_mask[w] = l.formation_mask

    def _to_steps(self, times):
        """Event times (s) to the step count at which they take effect (first step t >= time)."""
        steps = np.ceil(np.asarray(times, float) / self.dt - _EPS_T)
        return np.where(np.isfinite(steps), steps, NEVER).astype(np.int64)

    # --- one step ------------------------------------------------------------------------
    def controls(self, unit_actions, present=None, out=None):
        """Scale actions in [-1, 1] (B, N, 2) to (v m/s, omega rad/s); zero where `present`
        (B, N) is False, if given. out: a float64 array of the actions' shape to write them into.

        v = a0 v_max with allow_reverse, else (a0 + 1) / 2 v_max; omega = a1 omega_max. The
        forward-only v is computed as (a0 + 1) * (v_max / 2): halving is exact, so this is
        bit-for-bit 0.5 * (a0 + 1) * v_max. Each column is done on its own (no broadcast over
        the size-2 axis, which numpy runs slowly).
        """
        sc = self.scenario
        a = np.asarray(unit_actions)
        out = np.empty(a.shape) if out is None else out
        if kernels.enabled and present is not None and a.shape == out.shape == present.shape + (2,) \
                and a.dtype in _FLOATS:  # the kernel widens each float32 action exactly, as the copy below would
            kernels.controls(a, present, *self._scale, out)
            return out
        a = np.asarray(a, dtype=float)
        v = a[..., 0] * sc.v_max if sc.allow_reverse else (a[..., 0] + 1.0) * (0.5 * sc.v_max)
        w = a[..., 1] * sc.omega_max
        if present is not None:
            v, w = np.where(present, v, 0.0), np.where(present, w, 0.0)
        out[..., 0], out[..., 1] = v, w
        return out

    def step(self, unit_actions, observe=False):
        """Advance every world one dt under actions (B, N, 2) in [-1, 1]; absent slots ignore
        theirs. The step's outputs (rewards, contacts, nodes, ...) are new arrays; the world's
        state and the events are updated in place. observe: also return the observations of the
        new state (B, N, obs_dim) float32, as `observations()` would give them (with the compiled
        kernels, from the same call that places the nodes)."""
        staged = kernels.enabled and self._priority
        arc = staged and not self._follow  # the stage kernel moves the targets that keep their (v, omega)
        self._quiet -= 1
        self._until_end -= 1
        if not arc:  # numpy's target motion: nothing before the stage kernel reads the targets
            advance_target(self.target, self.waypoints, self.waypoint_index, self.is_waypoints, self.max_turn_rate,
                           self.dt, self._follow)
        a = np.asarray(unit_actions)
        if staged and self._quiet > 0 and a.dtype in _FLOATS and a.shape == self._controls.shape:
            # one compiled variant per dtype, not per memory layout too
            return self._step_quiet(np.ascontiguousarray(a), observe)
        controls = self.controls(a, self.present, self._controls)
        self.contacts = self.world.step(controls, self.dt)
        self.step_count += 1
        if self._quiet <= 0 and (self.step_count >= self._next_event).any():
            formation = self.formation_index
            self.terminated = self._events(self._all_worlds)
            if not np.array_equal(formation, self.formation_index):
                self._update_formation()
        else:  # nothing is due anywhere: _events would change nothing
            self.terminated = self._nobody
        self._set_ends()
        self.observed = self.present | self.terminated  # (B, N): present, or left this step
        if staged:
            wd = self.world
            outputs = self._outputs(observe)
            kernels.after_events(self.assigned, self.observed, *outputs, wd.touching, self.contacts, *self._fixed_args(),
                                 *wd.kernel_state(), batch=self.present.shape)
            return self._took(outputs, controls, observe)
        self._update_nodes()
        self._assign(self._all_worlds)
        self.distance_error = self._distance_error()
        self.reward = reward(self, controls)
        return self.observations() if observe else None

    def _step_quiet(self, actions, observe):
        """`step` when no world has an event due, after the targets' numpy motion if any, in one
        kernel call (kernels.quiet_step)."""
        wd = self.world
        # Nobody leaves: who is observed is who is present (the same array: until the next
        # step or reset, which replace `observed` before they write `present`).
        self.terminated, self.observed = self._nobody, self.present
        outputs = self._outputs(observe)
        wd.move_obstacles(self.dt)
        contacts = wd.contact_args()
        kernels.quiet_step(actions, self.assigned, self.present, *outputs, *contacts, *self._fixed_args(),
                           *wd.kernel_state(), batch=self.present.shape)
        self.contacts = wd.kernel_stepped(contacts)
        self._set_ends()
        return self._took(outputs, self._controls, observe)

    def _outputs(self, observe):
        """New arrays for what kernels.after_events writes: nodes (3, B, K, 2) (node_pos,
        node_vel, node_dir), assigned (B, N) int64, distance errors (B, N) m, rewards (B, N)
        (no rows if a term needs numpy's exp or clip) and, if `observe`, the observations. The
        nodes and distance errors are the Simulation's at once; `_took` keeps the others."""
        (b, k), n = self.node_mask.shape, self.assigned.shape[1]
        self.node_pos, self.node_vel, self.node_dir = nodes = np.empty((3, b, k, 2))
        self.distance_error = np.empty((b, n))
        return (nodes, np.empty((b, n), np.int64), self.distance_error, np.empty((0 if self._numpy_terms else b, n)),
                np.empty((b if observe else 0, n, self._obs_size), np.float32))

    def _fixed_args(self):
        """The Simulation's arguments of kernels.after_events and quiet_step from v_max to dt, in
        their order: the same objects from step to step, kept until a reset, a formation change
        or a new max_cycles replaces one of them."""
        if self._fixed is None:
            v_max, _, reverse = self._scale
            self._fixed = (v_max, reverse, self.target, self.node_offset, self.node_mask, self.present, self.priority,
                           self.step_count, self.world.obstacle_vel, self._weights, not self._follow, *self._stage,
                           self._controls, self.dt)
        return self._fixed

    def _took(self, outputs, controls, observe):
        """Keep what kernels.after_events wrote into `_outputs`; returns the observations if
        `observe`."""
        _, self.assigned, _, rewards, out = outputs
        self._node_dist = None
        self.reward = reward(self, controls) if self._numpy_terms else rewards
        return out if observe else None

    def _set_ends(self):
        """truncated (B,) bool: the episode reached max_cycles; done (B,) bool: truncated, or no
        robot is here or may still come; any_done: done.any(). Without a world that can have
        ended (the step counts and `alive` say), the shared all-False `_no_world` for both."""
        if self._until_end > 0 and self._all_alive:
            self.truncated = self.done = self._no_world
            self.any_done = False
        else:
            self.truncated = self.step_count >= self.max_cycles
            self.done = self.truncated | ~self.alive
            self.any_done = bool(self.done.any())

    def _events(self, worlds):
        """Apply leaves, joins and reshapes due at the current step; returns who left (B, N)."""
        k = self.step_count[:, None]
        sel = np.zeros(self.num_worlds, bool)
        sel[worlds] = True
        leaving = sel[:, None] & self.present & (k >= self.leave_step)
        self.present &= ~leaving
        self.departed |= leaving
        due = sel[:, None] & ~self.present & ~self.departed & (k >= self.join_step) & (k < self.leave_step)
        if due.any():
            self._spawn(due)
        self.world.active[:] = self.present
        self.formation_index = np.maximum((self.formation_step <= k).sum(-1) - 1, 0)
        self._schedule()
        return leaving

    def _schedule(self):
        """Step count (B,) at which each world next has something for `_events` to do: a present
        robot leaves, a waiting robot may join (a blocked join retries every step), or the
        formation changes."""
        k = self.step_count[:, None]
        waiting = ~self.present & ~self.departed & (self.join_step < self.leave_step) & (k < self.leave_step)
        nxt = np.minimum(np.where(self.present, self.leave_step, NEVER),
                         np.where(waiting, self.join_step, NEVER)).min(-1)
        later = np.where(self.formation_step > k, self.formation_step, NEVER).min(-1)
        self._next_event = np.minimum(nxt, later)
        self._quiet = int((self._next_event - self.step_count).min())  # steps before any world has one due
        # (B,) bool: a robot that has not joined yet may still join (present and departed change
        # only here, on the steps _events runs, so this stays exact between them)
        self.pending = (~self.present & ~self.departed & (self.join_step < self.leave_step)).any(-1)
        self.alive = self.present.any(-1) | self.pending  # (B,) bool: a robot is here or may still come
        self._all_alive = bool(self.alive.all())

    def _spawn(self, due):
        """Robots whose join time has come appear at their spawn pose if it is free; otherwise
        they wait for the next step (a spawn never creates an overlap)."""
        wd = self.world
        saved = wd.pose.copy(), wd.active.copy()
        wd.invalidate_geometry()
        wd.pose[due] = self.spawn_pose[due]
        wd.active[:] = self.present | due
        blocked = due & wd.overlaps()
        ok = due & ~blocked
        wd.pose[blocked] = saved[0][blocked]
        wd.velocity[ok] = 0.0
        self.present |= ok
        if ok.any():
            # A robot appearing against another body starts "touching": no event for that.
            wd.active[:] = self.present
            wd.refresh_contacts()

    def _update_formation(self):
        """Nodes of the current formation of every world (after a reshape or reset): their
        offsets (B, K, 2) m in the main target's frame and mask (B, K)."""
        b = np.arange(self.num_worlds)
        f = self.formation_index
        self.node_offset = node_offsets(self.formation_distance[b, f], self.formation_angle[b, f])
        self.node_mask = self.formation_mask[b, f]
        self._fixed = None  # the kernels' arguments hold the previous ones

    def _update_nodes(self):
        self.node_pos, self.node_vel, self.node_dir = node_states(self.target, self.node_offset)
        self._node_dist = None

    def _robot_node_dist(self):
        """Distances (N, K, B) m from every robot to every node, batch-last (cached per step)."""
        if self._node_dist is None:
            nz = np.ascontiguousarray(as_complex(self.node_pos).T)  # (K, B)
            z = as_complex(self.world.pose[..., :2]).T  # (N, B), as the world's geometry has it
            self._node_dist = length(z[:, None, :] - nz[None, :, :])
        return self._node_dist

    def robot_node_distances(self):
        """Distances (B, N, K) m from every robot to every node."""
        return self._robot_node_dist().transpose(2, 0, 1)

    def _assign(self, worlds):
        sc = self.scenario
        if kernels.enabled and sc.assignment == "priority":
            new = np.empty_like(self.assigned)
            kernels.priority_assignment(self.world.pose, self.node_pos, self.node_mask, self.present, self.priority,
                                        self.assigned, float(sc.hysteresis), new, batch=new.shape)
        else:
            new = assign(sc.assignment, self.robot_node_distances(), self.present, self.node_mask,
                         self.priority, self.assigned, sc.hysteresis)
        if len(worlds) == self.num_worlds:
            self.assigned = new
        else:
            sel = np.zeros(self.num_worlds, bool)
            sel[worlds] = True
            self.assigned = np.where(sel[:, None], new, self.assigned)

    def _distance_error(self):
        """Distance (B, N) m of each robot to its assigned node; 0 without a node."""
        if kernels.enabled:
            out = np.empty(self.assigned.shape)
            kernels.distance_error(self.world.pose, self.node_pos, self.assigned, out)
            return out
        d = self._robot_node_dist()  # (N, K, B)
        n, k, b = d.shape
        a = self.assigned.T  # (N, B)
        flat = (np.arange(n)[:, None] * k + np.maximum(a, 0)) * b + np.arange(b)
        return np.where(a >= 0, d.ravel()[flat], 0.0).T

    @property
    def contacts_robot(self):
        """(B, N) int64: contact events this step with other robots (a view of `contacts`)."""
        return self.contacts[..., 0]

    @property
    def contacts_obstacle(self):
        """(B, N) int64: contact events this step with obstacles."""
        return self.contacts[..., 1]

    @property
    def contacts_wall(self):
        """(B, N) int64: 1 where a wall contact started this step."""
        return self.contacts[..., 2]

    @property
    def node_heading(self):
        """(B, K) rad: each node's heading, the angle of `node_dir` (B, K, 2) = (cos, sin)."""
        return np.arctan2(self.node_dir[..., 1], self.node_dir[..., 0])

    @property
    def time(self):
        """(B,) s: simulated time of each world."""
        return self.step_count * self.dt

    def observations(self):
        """Per-robot observations (B, N, obs_dim) float32 (zeros for absent slots)."""
        return self.layout.build(self)
