"""The batched episode engine shared by the PettingZoo env and the vector env.

`Simulation` owns B worlds of one scenario as arrays and runs one step as `step.py` documents:
scaled controls -> world physics -> events (leave, join, reshape) -> main target -> nodes ->
assignment -> distance errors, rewards, observations. Adapters only validate input and
reshape output. Events run in Python, and only on the steps where some world has one due
(`_next_event`); every other stage is a compiled kernel of its own module.
"""

from __future__ import annotations

import numpy as np

from .assignment import assign
from .observations import ObservationLayout
from .rewards import reward_weights
from .step import AFTER, ASSIGN, NODES, OBSERVE, PHYSICS, TARGETS, Episode, Settings, run
from .structure import advance_target, node_offsets
from .jit import plain
from .uncertainty import Channels
from .world import World

_EPS_T = 1e-9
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
        self.layout = ObservationLayout.of(scenario)
        self._obs_size = self.layout.size
        self.world = None
        self._all_worlds = np.arange(num_worlds)
        self._nobody = np.zeros((num_worlds, self.dims[0]), bool)
        self._nobody.flags.writeable = False  # `terminated` on steps without events: shared, never written
        self._no_world = np.zeros(num_worlds, bool)
        self._no_world.flags.writeable = False  # `truncated` and `done` while no world can have ended
        self._priority = scenario.assignment == "priority"  # the assignment the kernels run
        self._feedback = float(scenario.structure_feedback)
        self.max_cycles = scenario.cycles

    @property
    def max_cycles(self):
        """Steps after which an episode is truncated (settable; takes effect at the next step)."""
        return self._max_cycles

    @max_cycles.setter
    def max_cycles(self, value):
        sc = self.scenario
        self._max_cycles = value
        self._settings = Settings(float(sc.v_max), float(sc.omega_max), bool(sc.allow_reverse), self.dt,
                                  float(sc.hysteresis), int(value), bool(sc.reward.per_second), reward_weights(sc.reward),
                                  self.layout.slots())
        self._kept = None
        if self.world is not None:
            self._until_end = value - int(self.step_count.max())  # steps before a world can truncate

    # --- episode start -------------------------------------------------------------------
    def reset(self, layouts, worlds=None, generators=None):
        """Start episodes from `layouts` (one Layout per world); `worlds` selects which worlds
        (indices) to restart, all when None (layouts then has B entries); `generators`, one numpy
        Generator per layout, draw their noise (needed when the scenario has some)."""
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
        sel = np.zeros(self.num_worlds, bool)
        sel[w] = True
        self.channels.announce(self.world, np.repeat(sel[:, None], self.dims[0], 1))
        self.channels.start(w, generators)
        self.world.refresh_contacts()
        self._update_formation()
        self._follow = bool(self.is_waypoints.any())  # some main target steers to waypoints
        self.contacts[w] = 0
        self.terminated[w] = False
        self.observed = self.present | self.terminated
        out = self._outputs(False)
        episode, settings = self._kernel_args()
        contacts = (self.world.contact_flags, self.world.contact_flags, self.contacts)
        # the nodes where the targets start (no TARGETS: they do not move), then the assignment
        previous = np.where(sel[:, None], -1, self.assigned)  # a new episode has no assignment to keep
        views = self.channels.state.node[~sel].copy()  # the other worlds' assignment stays, and what they heard
        run(NODES | ASSIGN if self._priority else NODES, self._controls, previous, self.observed, out, contacts,
            episode, self.world.kernel_args(), settings, 0, self.num_worlds, self._u)
        self.channels.state.node[~sel] = views
        block, assigned = out[:2]
        new = assigned if self._priority else self._assignment(block, previous)
        assigned[:] = np.where(sel[:, None], new, self.assigned)
        run(AFTER, self._controls, self.assigned, self.observed, out, contacts, episode, self.world.kernel_args(),
            settings, 0, self.num_worlds, self._u)
        self._took(out)
        if self.channels.delay:  # their first observation, seen until `delay` steps have passed
            self.channels.restarted(self._observe_now(), self.observed, w)
        self.reward[w] = 0.0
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
        self._nominal = self.target[:, 3:5].copy()  # (v m/s, omega rad/s) before any formation feedback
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
        self.channels = Channels(self.scenario, self.layout, b, n)  # noise, delay, communication
        self._u = plain(self.channels.state)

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
            self._nominal[w] = l.target[3:5]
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
    def step(self, unit_actions, observe=False):
        """Advance every world one dt under actions (B, N, 2) in [-1, 1]; absent slots ignore
        theirs. The step's outputs (rewards, contacts, nodes, ...) are new arrays; the world's
        state and the events are updated in place. observe: also return the observations of the
        new state (B, N, obs_dim) float32, as `observations()` would give them."""
        self._quiet -= 1
        self._until_end -= 1
        if self._feedback > 0.0:
            self._slow_down()
        if self._follow:  # waypoint steering; the kernels move the other targets
            advance_target(self.target, self.waypoints, self.waypoint_index, self.is_waypoints, self.max_turn_rate,
                           self.dt, True)
        a = np.ascontiguousarray(unit_actions, np.float64)  # float32 widens exactly; one compiled variant for every dtype
        if a.shape != self._controls.shape:
            raise ValueError(f"actions must have shape {self._controls.shape} (worlds, robot slots, 2), got {a.shape}")
        wd, (episode, settings), u = self.world, self._kernel_args(), self._u
        if self.channels.noisy:
            self.channels.draw(self._all_worlds)
        observe = observe or bool(self.channels.delay)  # the delay keeps every step's observations
        nodes = (0 if self._follow else TARGETS) | NODES  # the waypoint steering moved its targets above
        state = wd.move_obstacles(self.dt)
        now, counts = wd.new_contacts()
        out = self._outputs(observe)
        if self._priority and self._quiet > 0:
            # Nobody leaves: who is observed is who is present (the same array: until the next
            # step or reset, which replace `observed` before they write `present`).
            self.terminated, self.observed = self._nobody, self.present
            run(PHYSICS | nodes | ASSIGN | AFTER, a, self.assigned, self.observed, out, (wd.contact_flags, now, counts), episode, state,
                settings, 0, self.num_worlds, u)
            wd.contact_flags = now
        else:
            run(PHYSICS, a, self.assigned, self.observed, out, (wd.contact_flags, now, counts), episode, state, settings,
                0, self.num_worlds, u)
            wd.contact_flags = now  # a robot that joins below refreshes it
            if self._quiet <= 0 and (self.step_count >= self._next_event).any():
                formation = self.formation_index
                self.terminated = self._events(self._all_worlds)
                if not np.array_equal(formation, self.formation_index):
                    self._update_formation()
                    episode, settings = self._kernel_args()
            else:  # nothing is due anywhere: _events would change nothing
                self.terminated = self._nobody
            self.observed = self.present | self.terminated  # (B, N): present, or left this step
            rest = nodes | ASSIGN | AFTER
            if not self._priority:
                run(nodes, a, self.assigned, self.observed, out, (now, now, counts), episode, state, settings, 0,
                    self.num_worlds, u)
                out[1][:] = self._assignment(out[0], self.assigned)  # assigned, from the nodes
                rest = AFTER
            # AFTER reads the contacts now (refreshed if a robot joined) and the counts
            run(rest, a, self.assigned, self.observed, out, (now, wd.contact_flags, counts), episode, state, settings, 0,
                self.num_worlds, u)
        self.contacts = counts
        self._set_ends()
        obs = self._took(out)
        if self.channels.delay:
            return self.channels.push(obs, self.observed)
        return obs if observe else None

    def _slow_down(self):
        """Formation feedback (Ren & Beard 2004), the scenario's `structure_feedback` k (1/m): the
        main target runs at (v, omega) / (1 + k e), e (m) the mean distance error of the robots
        with a node after the last step, so the structure waits for robots held up on the way.
        Waypoint trajectories re-choose omega from their geometry: only v is scaled there."""
        on = self.present & (self.assigned >= 0)
        e = np.where(on, self.distance_error, 0.0).sum(-1) / np.maximum(on.sum(-1), 1)
        scale = 1.0 / (1.0 + self._feedback * e)
        self.target[:, 3] = self._nominal[:, 0] * scale
        self.target[:, 4] = np.where(self.is_waypoints, self.target[:, 4], self._nominal[:, 1] * scale)

    def _kernel_args(self):
        """(episode, settings): the `Episode` and `Settings` as the kernels take them (`jit.plain`),
        kept until a reset or formation change replaces an array of the episode, or a new
        max_cycles the settings."""
        if self._kept is None:
            episode = Episode(self.target, self.node_offset, self.node_mask, self.present, self.priority,
                              self.step_count, self._controls)
            self._kept = plain(episode), plain(self._settings)
        return self._kept

    def _outputs(self, observe):
        """New outputs of a step (obs only if `observe`): `Outputs`' fields, a plain tuple (cheaper to dispatch)."""
        b, (n, _, k) = self.num_worlds, self.dims[:3]
        return (np.empty((3, b, k, 2)), np.empty((b, n), np.int64), np.empty((b, n)), np.empty((b, n)),
                np.empty((b if observe else 0, n, self._obs_size), np.float32))

    def _took(self, out):
        """Keep a step's outputs (`_outputs`) as the Simulation's arrays; returns its observations."""
        self._nodes, self.assigned, self.distance_error, self.reward, obs = out  # nodes: (3, B, K, 2)
        return obs

    def _assignment(self, nodes, previous):
        """The scenario's assignment (B, N) int64 of robots to nodes (the (3, B, K, 2) block of
        `Outputs`) from `previous` (B, N)."""
        sc = self.scenario
        return assign(sc.assignment, self.world.pose, nodes[0], self.present, self.node_mask, self.priority, previous,
                      sc.hysteresis)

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
        wd.pose[due] = self.spawn_pose[due]
        wd.active[:] = self.present | due
        blocked = due & wd.overlaps()
        ok = due & ~blocked
        wd.pose[blocked] = saved[0][blocked]
        wd.velocity[ok] = 0.0
        self.present |= ok
        self.channels.announce(wd, ok)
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
        self._kept = None

    node_pos = property(lambda self: self._nodes[0], doc="(B, K, 2) m: the nodes (a view of the step's node block).")
    node_vel = property(lambda self: self._nodes[1], doc="(B, K, 2) m/s: the nodes' velocities.")
    node_dir = property(lambda self: self._nodes[2], doc="(B, K, 2): (cos, sin) of each node's heading.")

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
    def time(self):
        """(B,) s: simulated time of each world."""
        return self.step_count * self.dt

    def observations(self):
        """Per-robot observations (B, N, obs_dim) float32 (zeros for absent slots), those of
        `observation_delay` steps ago when the scenario sets one."""
        if self.channels.delay:
            return self.channels.seen(self.observed)
        return self._observe_now()

    def _observe_now(self):
        """The observations (B, N, obs_dim) float32 of the state now."""
        obs = np.empty((*self.present.shape, self._obs_size), np.float32)
        out = (self._nodes, self.assigned, self.distance_error, self.reward, obs)  # OBSERVE writes obs only
        contacts = (self.world.contact_flags, self.world.contact_flags, self.contacts)
        episode, settings = self._kernel_args()
        run(OBSERVE, self._controls, self.assigned, self.observed, out, contacts, episode, self.world.kernel_args(),
            settings, 0, self.num_worlds, self._u)
        return obs
