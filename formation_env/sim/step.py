"""One step of B worlds, compiled, in the documented order: scaled controls -> world physics ->
(events, in Python, on the steps they are due) -> main target -> nodes -> assignment ->
distance errors, rewards, observations. `Simulation` runs them through one compiled entry,
`run`, which takes the stages to run as bits: all at once on steps without events, around the
events otherwise.

Arguments travel in named groups: the world's `WorldState`, the episode's `Episode` (the same
objects from step to step), the `Settings` (numbers), the step's `Contacts` and `Outputs`;
from Python as `jit.plain` tuples, named again on entry (`_named`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .assignment import heard_dictatorship, node_tree, serial_dictatorship
from .assignment import scratch as assignment_scratch
from .jit import jit
from .observations import Slots, observe_worlds
from .rewards import reward_world
from .structure import Nodes, move_target, nodes_of, place_nodes
from .uncertainty import actuate, commanded, hear, uncertainty_of
from .world import Touch, advance, gaps, grid_of, neighbour_scratch, neighbours, state_of, touch_of


class Episode(NamedTuple):
    """What the steps of an episode read and write in place: target (B, 5) main targets (x m,
    y m, theta rad, v m/s, omega rad/s); offset (B, K, 2) m nodes in the target's frame;
    node_mask (B, K), present (B, N) bool; priority (B, N) int64 (Algorithm 1, lower first);
    step_count (B,) int64; controls (B, N, 2) the step's (v m/s, omega rad/s)."""

    target: np.ndarray
    offset: np.ndarray
    node_mask: np.ndarray
    present: np.ndarray
    priority: np.ndarray
    step_count: np.ndarray
    controls: np.ndarray


class Settings(NamedTuple):
    """The numbers of a step: action scaling (v_max m/s, omega_max rad/s, allow_reverse), dt s,
    hysteresis m (assignment), max_cycles, per_second and weights (`rewards.reward_weights`),
    slots (`observations.Slots`)."""

    v_max: float
    omega_max: float
    allow_reverse: bool
    dt: float
    hysteresis: float
    max_cycles: int
    per_second: bool
    weights: np.ndarray
    slots: Slots


class Contacts(NamedTuple):
    """A step's contacts: was (`Touch`; from Python packed, `world.touch_of`) before it, now (the
    same, zeroed on entry) and the events counts (B, N, 3) int64 (robots, obstacles, wall), zeroed."""

    was: Touch
    now: Touch
    counts: np.ndarray


class Outputs(NamedTuple):
    """What a step writes, new arrays each step: nodes (`Nodes`; from Python the (3, B, K, 2)
    block of pos, vel, dir), assigned (B, N) int64 (-1: no
    node; filled by the ASSIGN stage or the caller), error (B, N) m, rewards (B, N) and
    obs (B, N, size) float32 (no rows: not observed)."""

    nodes: Nodes
    assigned: np.ndarray
    error: np.ndarray
    rewards: np.ndarray
    obs: np.ndarray


@jit
def _settings_of(s):
    """s (`Settings` or its `jit.plain` tuple) as `Settings`."""
    return Settings(s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], Slots(*s[8]))


@jit
def _named(contacts, episode, w, s, u):
    """The groups of a kernel called from Python, given as `jit.plain` tuples or named already;
    w: (`WorldState`, `grid.Grid`) (`World.kernel_args`), returned as two."""
    was, now, counts = contacts
    return (Contacts(touch_of(was), touch_of(now), counts), Episode(*episode), state_of(w[0]), grid_of(w[1]),
            _settings_of(s), uncertainty_of(u))


@jit
def _outputs_of(out):
    return Outputs(nodes_of(out[0]), out[1], out[2], out[3], out[4])


@jit
def _physics(actions, contacts, episode, w, g, s, first, stop, u):
    """Worlds first..stop-1: actions (B, N, 2) in [-1, 1] scaled to controls (v = a0 v_max, or
    (a0 + 1) v_max / 2 forward only; omega = a1 omega_max; zero for absent slots), the world
    step (`world.advance`, obstacles already moved, neighbours into `grid.Grid` g) under them,
    or under them with actuation noise (`Uncertainty` u), step_count + 1."""
    half = 0.5 * s.v_max
    for b in range(first, stop):
        for i in range(episode.present.shape[1]):
            a0, a1 = float(actions[b, i, 0]), float(actions[b, i, 1])
            on = episode.present[b, i]
            episode.controls[b, i, 0] = (a0 * s.v_max if s.allow_reverse else (a0 + 1.0) * half) if on else 0.0
            episode.controls[b, i, 1] = a1 * s.omega_max if on else 0.0
        episode.step_count[b] += 1
    noisy = u.noise.shape[2] > 0 and (u.sigma[0] > 0.0 or u.sigma[1] > 0.0)
    applied = actuate(episode.controls, episode.present, u, s, first, stop) if noisy else episode.controls
    advance(w, g, applied, s.dt, contacts.was, contacts.now, contacts.counts, first, stop)
    if noisy:
        commanded(w, episode.controls, first, stop)


@jit
def _assign(pose, node_pos, node_mask, present, priority, previous, hysteresis, out, first, stop):
    """Algorithm 1 in worlds first..stop-1 into out (B, N) from the previous assignment (B, N):
    robots at pose (B, N, 3), nodes at node_pos (B, K, 2) m, the `Episode`'s node_mask, present
    and priority. Arrays come whole and alone, not in their groups nor as views of a world: each
    array handed to a call or view made costs a reference count each way, per world."""
    work, box = assignment_scratch(present.shape[1], node_mask.shape[1])
    for b in range(first, stop):
        live = node_tree(node_pos, node_mask, work, box, b)
        serial_dictatorship(pose, node_pos, live, present, priority, previous, hysteresis, out, work, box, b)


@jit
def _assign_heard(w, episode, nodes, previous, hysteresis, out, scratch, b, u):
    """Algorithm 1 in world b with a comm_range: each robot on the node choices it heard
    (`Uncertainty` u), on dense distances (who heard what is per pair anyway); scratch: (dist
    (N, K), order (N,) int64, taken (K,) bool)."""
    dist, order, taken = scratch
    _node_distances(w, nodes, dist, b)
    heard_dictatorship(dist, episode.node_mask[b], episode.present[b], episode.priority[b], previous[b], hysteresis,
                       out[b], order, taken, u.heard[b], u.node[b])


@jit
def _node_distances(w, nodes, dist, b):
    """dist (N, K) m: from each robot of world b to each node."""
    for i in range(dist.shape[0]):
        for j in range(dist.shape[1]):
            dx, dy = w.pose[b, i, 0] - nodes.pos[b, j, 0], w.pose[b, i, 1] - nodes.pos[b, j, 1]
            dist[i, j] = math.sqrt(dx * dx + dy * dy)


@jit
def _errors(w, nodes, assigned, error, b):
    """Distance error (B, N) m of each robot of world b to its node; 0 without one."""
    for i in range(assigned.shape[1]):
        k = assigned[b, i]
        dx, dy = w.pose[b, i, 0] - nodes.pos[b, max(k, 0), 0], w.pose[b, i, 1] - nodes.pos[b, max(k, 0), 1]
        error[b, i] = math.sqrt(dx * dx + dy * dy) if k >= 0 else 0.0


@jit
def _after_events(observed, out, contacts, episode, w, g, s, first, stop, u):
    """Worlds first..stop-1 once targets, nodes and assignment are in place: the distance
    errors, the rewards of the observed (B, N) robots and, if out.obs has rows, the
    observations, into `Outputs` out. g: the neighbour `grid.Grid`."""
    near = np.empty((3, stop, w.active.shape[1]))
    if s.weights[5]:  # the proximity term's gaps
        robots, obstacles = neighbours(w, g)
        gaps(w, robots, obstacles, neighbour_scratch(w), near, first, stop)
    for b in range(first, stop):
        _errors(w, out.nodes, out.assigned, out.error, b)
        reward_world(out.rewards, w, out.error, out.assigned, contacts.counts, contacts.now.any, episode.controls, s,
                     observed, near, b)
    if out.obs.shape[0]:
        _observe(out, episode, w, g, s, observed, first, stop, u)


PHYSICS, TARGETS, NODES, ASSIGN, AFTER, OBSERVE = 1, 2, 4, 8, 16, 32  # the stages `run` runs, as bits


@jit
def _observe(out, episode, w, g, s, observed, first, stop, u):
    """The observations of worlds first..stop-1 into out.obs, from out's nodes and assignment."""
    progress = np.empty(stop)
    for b in range(first, stop):
        progress[b] = min(episode.step_count[b] / s.max_cycles, 1.0)
    observe_worlds(out.obs, w, out.nodes, out.assigned, progress, s.slots, observed, first, stop, g, u)


@jit
def run(stages, actions, previous, observed, out, contacts, episode, w, s, first, stop, u):
    """The `stages` (bits) of worlds first..stop-1, in this order: PHYSICS (`_physics`), TARGETS
    (main targets along their constant arcs), NODES (into out's nodes), ASSIGN (Algorithm 1 into
    out.assigned from previous), AFTER (`_after_events`), OBSERVE (out.obs only). Python's one
    entry to the step, so that one compiled body serves all: a step with no event due runs them
    from PHYSICS to AFTER in one call; one with events PHYSICS, the events, then the rest; a reset
    NODES and ASSIGN, then AFTER; `observations()` OBSERVE. NODES also runs the robots'
    communication (`uncertainty.hear`) with a comm_range. The groups come as `jit.plain`
    tuples (or named), u the `Uncertainty`."""
    contacts, episode, w, g, s, u = _named(contacts, episode, w, s, u)
    out = _outputs_of(out)
    if stages & PHYSICS:
        _physics(actions, contacts, episode, w, g, s, first, stop, u)
    for b in range(first, stop):
        if stages & TARGETS:
            move_target(episode.target, s.dt, b)
        if stages & NODES:
            place_nodes(episode.target, episode.offset, out.nodes, b)
            if u.heard.shape[1]:
                hear(w, u, b)
    if stages & ASSIGN:
        if u.heard.shape[1]:
            n, k = episode.present.shape[1], episode.node_mask.shape[1]
            scratch = (np.empty((n, k)), np.empty(n, np.int64), np.empty(k, np.bool_))
            for b in range(first, stop):
                _assign_heard(w, episode, out.nodes, previous, s.hysteresis, out.assigned, scratch, b, u)
        else:
            _assign(w.pose, out.nodes.pos, episode.node_mask, episode.present, episode.priority, previous,
                    s.hysteresis, out.assigned, first, stop)
    if stages & AFTER:
        _after_events(observed, out, contacts, episode, w, g, s, first, stop, u)
    if stages & OBSERVE:
        _observe(out, episode, w, g, s, observed, first, stop, u)
