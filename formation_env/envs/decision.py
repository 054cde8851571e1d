"""The decision period shared by the parallel and vector envs: one env step applies the given
actions for `action_repeat` engine steps of dt (s), so a policy decides every dt * action_repeat s.

A world's decision step ends early at the engine step where its episode ends (truncation at
max_cycles engine steps, or no robot here or to come), so episodes end exactly where they would.
Rewards and contact events are summed over the engine steps the world was in its period; a robot
that leaves inside it reports its observation of the step it left; a robot that joins inside it
has been given no action, so it stands still (v = 0, omega = 0) until the period ends.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Decision(NamedTuple):
    """What one env step saw, arrays over (B worlds, N slots): obs (B, N, obs_dim) float32, reward
    (B, N) summed over the period, contacts (B, N, 3) events summed, terminated (B, N) left in the
    period; truncated, done (B,) at the world's last engine step; any_done bool; observed (B, N)
    present or left; distance_error (B, N) m and node (B, N) after the world's last engine step.
    From one engine step these are the simulation's own arrays: read them, never write them."""

    obs: np.ndarray
    reward: np.ndarray
    contacts: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    done: np.ndarray
    any_done: bool
    observed: np.ndarray
    distance_error: np.ndarray
    node: np.ndarray


def check_action_repeat(value):
    """`value` as an int >= 1 (engine steps per env step), else a ValueError naming it."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"action_repeat must be an integer >= 1 (engine steps per env step), got {value!r}")
    return int(value)


def engine_step(sim, actions):
    """One engine step of `sim` under unit actions (B, N, 2) as a `Decision` of its own arrays."""
    obs = sim.step(actions, observe=True)
    return Decision(obs, sim.reward, sim.contacts, sim.terminated, sim.truncated, sim.done, sim.any_done,
                    sim.observed, sim.distance_error, sim.assigned)


def decide(sim, actions, repeat, after_engine_step=None):
    """One env step: `repeat` engine steps of `sim` under unit actions (B, N, 2) in [-1, 1], ended
    early in a world whose episode ends (see the module docstring); `after_engine_step()` is called
    after each engine step (the evaluation harness samples its metrics there). A world that ended
    early is stepped on with the others and its outputs dropped: the caller resets it."""
    if repeat == 1:
        step = engine_step(sim, actions)
        if after_engine_step is not None:
            after_engine_step()
        return step
    # Joiners got no action: the unit action of v = 0, omega = 0 (absent slots ignore theirs).
    still = np.array([0.0 if sim.scenario.allow_reverse else -1.0, 0.0])
    actions = np.where(sim.present[..., None], actions, still)
    live = np.ones(sim.num_worlds, bool)  # worlds still inside their decision period
    total, left_obs, present = None, None, None
    for _ in range(repeat):
        step = engine_step(sim, actions)
        if after_engine_step is not None:
            after_engine_step()
        if total is None:
            total = Decision(*(np.array(x) for x in step[:6]), False, None, step.distance_error.copy(), step.node.copy())
            left_obs, present = step.obs.copy(), sim.present.copy()
        else:
            _accumulate(total, step, live, left_obs, present, sim.present)
        live &= ~step.done
        if not live.any():
            break
    total.obs[total.terminated] = left_obs[total.terminated]  # a leaver's last observation
    return total._replace(any_done=bool(total.done.any()), observed=present | total.terminated)


def _accumulate(total, step, live, left_obs, present, now_present):
    """Add one engine step's outputs to `total` in the worlds still `live` (B,)."""
    w = live
    total.reward[w] += step.reward[w]
    total.contacts[w] += step.contacts[w]
    leaving = w[:, None] & step.terminated
    left_obs[leaving] = step.obs[leaving]
    total.terminated[leaving] = True
    for mine, theirs in ((total.obs, step.obs), (total.truncated, step.truncated), (total.done, step.done),
                         (total.distance_error, step.distance_error), (total.node, step.node), (present, now_present)):
        mine[w] = theirs[w]
