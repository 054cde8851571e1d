"""Episode metrics and the score, one yardstick for every policy (docs/scoring.md): an
`EpisodeRecorder` traces a parallel env's world, `episode_metrics` scores the `EpisodeTrace`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sim.assignment import optimal_assignment

CONVERGE_EPSILON = 0.02  # m: formation error below which the formation counts as reached
CONVERGE_HOLD = 5.0  # s: ... and must stay below for this long
FINAL_FRACTION = 0.1  # the "final" error averages the last 10 % of the episode
SCORE_TRACK_SCALE = 0.1  # m: whole-episode mean error at which the tracking term is 1/e
SCORE_FINAL_SCALE = 0.02  # m: final error at which the final term is 1/e


@dataclass
class EpisodeTrace:
    """Per-step arrays of one episode (T samples, N robot slots, K node slots): t (T,) s; present
    (T, N) bool; error (T, N) m to the assigned node (nan if absent or no node); pose (T, N, 3);
    omega (T, N) rad/s; node_pos (T, K, 2); node_mask (T, K); contacts (T, N, 3) events started
    (robot, obstacle, wall); gap_robot, gap_obstacle (T, N) m; avoiding (T, N) bool or None when
    the policy reports no mode; events: times (s) of joins, leaves and reshapes."""

    t: np.ndarray
    present: np.ndarray
    error: np.ndarray
    pose: np.ndarray
    omega: np.ndarray
    node_pos: np.ndarray
    node_mask: np.ndarray
    contacts: np.ndarray
    gap_robot: np.ndarray
    gap_obstacle: np.ndarray
    avoiding: np.ndarray | None
    events: list


class EpisodeRecorder:
    """Collects an `EpisodeTrace` from a `FormationParallelEnv`: call `record` after reset and each step."""

    def __init__(self, env):
        self.env, self._rows, self._events, self._last = env, [], [], None

    def record(self, avoiding=None):
        """Sample the world now; `avoiding` (N,) bool marks robots in obstacle avoidance."""
        sim = self.env.sim
        wd = sim.world
        present = sim.present[0].copy()
        err = np.where(present & (sim.assigned[0] >= 0), sim.distance_error[0], np.nan)
        gap_r, gap_o = wd.min_gaps()
        signature = (present.tobytes(), sim.formation_index[0])
        if self._last is not None and signature != self._last:
            self._events.append(float(sim.time[0]))
        self._last = signature
        self._rows.append((
            float(sim.time[0]), present, err, wd.pose[0].copy(), wd.velocity[0, :, 1].copy(),
            sim.node_pos[0].copy(), sim.node_mask[0].copy(),
            sim.contacts[0].copy() if self._rows else np.zeros((present.size, 3), np.int64),
            gap_r[0].copy(), gap_o[0].copy(),
            None if avoiding is None else np.asarray(avoiding, bool) & present,
        ))

    def trace(self):
        """The recorded `EpisodeTrace`."""
        cols = list(zip(*self._rows))
        stack = [np.array(c) for c in cols[:10]]
        avoiding = None if any(a is None for a in cols[10]) else np.array(cols[10])
        return EpisodeTrace(*stack, avoiding=avoiding, events=list(self._events))


def formation_error(trace):
    """e(t) (T,) m: mean distance of present robots to their assigned nodes (nan if none)."""
    valid = ~np.isnan(trace.error)
    total = np.where(valid, trace.error, 0.0).sum(-1)
    return np.where(valid.any(-1), total / np.maximum(valid.sum(-1), 1), np.nan)


def shape_error(trace):
    """Assignment-free error (T,) m: mean distance under the best matching of robots to nodes."""
    d = trace.pose[:, :, None, :2] - trace.node_pos[:, None, :, :]
    dist = np.hypot(d[..., 0], d[..., 1])
    match = optimal_assignment(dist, trace.present, trace.node_mask)
    ok = match >= 0
    picked = np.take_along_axis(dist, np.clip(match, 0, None)[..., None], -1)[..., 0]
    return np.where(ok.any(-1), np.where(ok, picked, 0.0).sum(-1) / np.maximum(ok.sum(-1), 1), np.nan)


def converge_time(t, e, epsilon=CONVERGE_EPSILON, hold=CONVERGE_HOLD, start=0.0):
    """First time >= start (s) from which e stays below epsilon (m) for `hold` s; None if never.
    The hold must fit inside the episode: a formation reached in its last `hold` s has not been
    shown to stay reached."""
    below = (e < epsilon) & (t >= start - 1e-9)
    last_above = np.maximum.accumulate(np.where(below, -1, np.arange(len(t))))  # latest sample not below
    for i in np.flatnonzero(below):
        end = np.searchsorted(t, t[i] + hold - 1e-9)
        if end >= len(t):
            return None
        if last_above[end] < i:
            return float(t[i] - start)
    return None


def episode_metrics(trace, epsilon=CONVERGE_EPSILON, hold=CONVERGE_HOLD):
    """One row of metrics (dict, SI units) for an `EpisodeTrace`; see docs/scoring.md."""
    t = trace.t
    e = formation_error(trace)
    se = shape_error(trace)
    final = t >= t[-1] - FINAL_FRACTION * (t[-1] - t[0]) - 1e-9
    tc = converge_time(t, e, epsilon, hold)
    after = t >= (tc if tc is not None else np.inf)
    reconf = [converge_time(t, e, epsilon, hold, start=ev) for ev in trace.events]
    c = trace.contacts.sum(axis=(0, 1))
    n_rr, n_ro, n_rw = int(c[0]) // 2, int(c[1]), int(c[2])
    step = np.diff(trace.pose[..., :2], axis=0)
    present_robots = max(int(trace.present.any(0).sum()), 1)
    live = trace.present[1:] & trace.present[:-1]
    domega = np.abs(np.diff(trace.omega, axis=0)) / np.diff(t)[:, None]
    row = {
        "formation_error_mean": _nan(np.nanmean, e),
        "formation_error_final": _nan(np.nanmean, e[final]),
        "formation_error_max_after_converge": _nan(np.nanmax, e[after]) if tc is not None else np.nan,
        "shape_error_mean": _nan(np.nanmean, se), "shape_error_final": _nan(np.nanmean, se[final]),
        "converge_time": tc,
        "reconfiguration_time": None if not reconf else (np.nan if None in reconf else float(np.mean(reconf))),
        "reconfigurations": len(trace.events),
        "collisions_robot": n_rr, "collisions_obstacle": n_ro, "collisions_wall": n_rw,
        "collision_free": n_rr + n_ro + n_rw == 0,
        # touching bodies may sit within rounding of each other: report 0, not -1e-12
        "min_clearance": max(0.0, float(min(np.min(trace.gap_robot), np.min(trace.gap_obstacle)))),
        "min_clearance_robot": max(0.0, float(np.min(trace.gap_robot))),
        "min_clearance_obstacle": max(0.0, float(np.min(trace.gap_obstacle))),
        "path_length": float(np.where(live, np.hypot(step[..., 0], step[..., 1]), 0.0).sum() / present_robots),
        "mean_abs_omega": float(np.abs(trace.omega[trace.present]).mean()),
        "smoothness": float(domega[live].mean()) if live.any() else 0.0,
        "avoidance_fraction": (float(trace.avoiding[trace.present].mean()) if trace.avoiding is not None else np.nan),
        "duration": float(t[-1] - t[0]),
    }
    row["success"] = bool(tc is not None and row["formation_error_final"] < epsilon and row["collision_free"])
    row["score"] = score(row)
    return row


def score(row):
    """Scalar in [0, 100], higher is better: 100 / (1 + collision events) *
    (exp(-mean error / 0.1 m) + exp(-final error / 0.02 m)) / 2."""
    safe = 1.0 / (1 + row["collisions_robot"] + row["collisions_obstacle"] + row["collisions_wall"])
    track = np.exp(-_finite(row["formation_error_mean"]) / SCORE_TRACK_SCALE)
    final = np.exp(-_finite(row["formation_error_final"]) / SCORE_FINAL_SCALE)
    return float(100.0 * safe * 0.5 * (track + final))


def _finite(x):
    return np.inf if x is None or not np.isfinite(x) else x


def _nan(reduce, x):
    """reduce(x) (np.nanmean, np.nanmax) as a float; nan, without a warning, when x is all nan."""
    x = np.asarray(x, float)
    return float(reduce(x)) if np.any(~np.isnan(x)) else np.nan
