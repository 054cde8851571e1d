"""The paper's two experiments reproduced (`formation-env reproduce`): batched rollouts of the
reference policy and the pass criteria of paper_spec.md section 11. The policy sees only
observations; the criteria read the simulator's arrays, the privileged view of a judge.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import formation_env
from formation_env.policies import ReferencePolicy

from .harness import atomic_write, progress_bar

TOL = 0.02  # m: "reached" (paper_spec section 11)


def rollout(scenario, seeds, progress=False, **params):
    """Run `len(seeds)` worlds of `scenario` under the reference policy, batched (a progress bar of
    its steps with `progress`); world w replays parallel_env(...).reset(seed=seeds[0] + w).
    Returns arrays over T steps: t (T,), error (T, B, N) m (nan when absent or without a node), gap_robot, gap_obstacle (T, B, N) m, contacts
    (T, B, N, 3) events, mode, body (T, B, N) the avoided body (`avoided_body`), theta_tilde
    (T, B, N) rad."""
    venv = formation_env.vector_env(scenario, num_worlds=len(seeds), seed=int(seeds[0]))
    policy = ReferencePolicy(venv, **params)
    obs, info = venv.reset()
    sim = venv.sim
    rows = {k: [] for k in ("t", "error", "gap_robot", "gap_obstacle", "contacts", "mode", "body", "theta_tilde")}
    steps = venv.scenario.cycles
    for k in progress_bar(steps, "step", progress, iterable=range(steps), desc=scenario):
        active = sim.present.copy()
        actions = policy.act_batch(obs)
        d = policy.diagnostics_batch
        which = avoided_body(sim, d)
        obs, _, _, _, info = venv.step(actions)
        gap_r, gap_o = sim.world.min_gaps()
        last = k == venv.scenario.cycles - 1  # the vector env has already reset the worlds then
        rows["t"].append((k + 1) * venv.dt)
        rows["error"].append(np.where(active & (info["node"] >= 0), info["distance_error"], np.nan))
        rows["gap_robot"].append(np.where(active, np.inf if last else gap_r, np.inf))
        rows["gap_obstacle"].append(np.where(active, np.inf if last else gap_o, np.inf))
        rows["contacts"].append(info["collisions"])
        rows["mode"].append(np.where(active, d["mode"], -1))
        rows["body"].append(np.where(active, which, -1))
        rows["theta_tilde"].append(np.where(active & (d["mode"] >= 0), d["setpoint"], np.nan))
    return {k: np.asarray(v) for k, v in rows.items()}


def avoided_body(sim, d):
    """Which body each robot avoids (B, N): -1 none, m < M the scenario obstacle m, M + j robot j.
    The policy's diagnostics give the body's centre in the robot's frame; the judge maps it to the
    world and takes the nearest body of that kind (a cluster: its nearest member)."""
    pose, wd = sim.world.pose, sim.world
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    loc = np.nan_to_num(d["obstacle_xy"])
    at = np.stack([pose[..., 0] + c * loc[..., 0] - s * loc[..., 1], pose[..., 1] + s * loc[..., 0] + c * loc[..., 1]], -1)
    m, n = wd.obstacle_mask.shape[1], pose.shape[1]
    obstacles = np.where(wd.obstacle_mask[..., None], wd.obstacle_pos, np.inf)[:, None]  # (B, 1, M, 2)
    robots = np.where((wd.active[:, None, :] & ~np.eye(n, dtype=bool))[..., None], pose[:, None, :, :2], np.inf)
    nearest = lambda centres: np.argmin(np.linalg.norm(at[:, :, None] - centres, axis=-1), -1)  # noqa: E731
    obstacle = nearest(obstacles) if m else np.zeros(pose.shape[:2], int)
    return np.where(d["mode"] == 1, np.where(d["obstacle_is_robot"], m + nearest(robots), obstacle), -1)


def episodes(body):
    """Avoidance episodes per trailing index of body (T, ...) (`avoided_body`): intervals of
    avoiding one body, so a switch from one body straight to another starts a new one."""
    before = np.concatenate([np.full_like(body[:1], -1), body[:-1]])
    return ((body >= 0) & (body != before)).sum(0)


def switches(body):
    """Switches from avoiding one body straight to avoiding another, per trailing index of body (T, ...)."""
    return ((body[1:] >= 0) & (body[:-1] >= 0) & (body[1:] != body[:-1])).sum(0)


def diamond_criteria(r):
    """paper_spec section 11, scenario A, per world (B,) arrays of the measured quantities."""
    t, e = r["t"], r["error"]
    at = lambda s: int(round(s / (t[1] - t[0]))) - 1  # noqa: E731  row of time s
    join = at(40.0)
    reached = e[join:, :, 3] < TOL
    first = np.where(reached.any(0), reached.argmax(0), np.iinfo(np.int64).max)
    late = (t >= 80.0) & (t <= 90.0)
    return {
        "triangle_error_40s": np.nanmax(e[join, :, :3], -1),
        "robot4_time_to_2cm": np.where(first < len(t), t[join + np.minimum(first, len(t) - join - 1)] - t[join], np.inf),
        "triangle_error_after_40s": np.nanmax(e[join:, :, :3], axis=(0, 2)),
        "error_90s": np.nanmax(e[-1], -1),
        "theta_tilde_p95_80_90s": np.nanpercentile(np.abs(r["theta_tilde"][late]), 95, axis=(0, 2)),
        "robot_contacts": r["contacts"][..., 0].sum(axis=(0, 2)), "min_gap_robot": r["gap_robot"].min(axis=(0, 2)),
    }


def obstacles_criteria(r):
    """paper_spec section 11, scenario B, per world, with avoidance seen body by body. Slots: 0 =
    R1 (O1 = obstacle 0 on its way), 1 = R2, 2 = R3 (O2 = obstacle 1)."""
    t, e, body = r["t"], r["error"], r["body"]
    at = lambda s: int(round(s / (t[1] - t[0]))) - 1  # noqa: E731
    only = lambda k, m: (body[:, :, k] == m).any(0) & ((body[:, :, k] == m) | (body[:, :, k] < 0)).all(0)  # noqa: E731
    avoiding = r["mode"] == 1
    return {
        "r1_avoids_only_o1": only(0, 0), "r3_avoids_only_o2": only(2, 1), "r2_avoidance_steps": avoiding[:, :, 1].sum(0),
        "r1_episodes": episodes(body[:, :, 0]), "r3_episodes": episodes(body[:, :, 2]),
        "body_switches": switches(body).sum(-1),
        "heading_error_avoiding": np.nanmax(np.where(avoiding, np.abs(r["theta_tilde"]), 0.0), axis=(0, 2)),
        "min_gap_obstacle": r["gap_obstacle"].min(axis=(0, 2)), "min_gap_robot": r["gap_robot"].min(axis=(0, 2)),
        "contacts": r["contacts"].sum(axis=(0, 2, 3)),
        "error_30s": np.nanmax(e[at(30.0)], -1), "error_60s": np.nanmax(e[-1], -1),
    }


# (scenario, measured key, threshold text, per-world check, seeds that must pass: "all" or a fraction)
CRITERIA = [
    ("paper_diamond", "triangle_error_40s", "< 0.02 m", lambda v: v < TOL, "all"),
    ("paper_diamond", "robot4_time_to_2cm", "<= 45 s", lambda v: v <= 45.0, "all"),
    ("paper_diamond", "triangle_error_after_40s", "< 0.05 m", lambda v: v < 0.05, "all"),
    ("paper_diamond", "error_90s", "< 0.02 m", lambda v: v < TOL, "all"),
    ("paper_diamond", "theta_tilde_p95_80_90s", "< 0.2 rad", lambda v: v < 0.2, "all"),
    ("paper_diamond", "robot_contacts", "0 in >= 95 % of seeds", lambda v: v == 0, 0.95),
    ("paper_obstacles", "r1_avoids_only_o1", "true", lambda v: v.astype(bool), "all"),
    ("paper_obstacles", "r3_avoids_only_o2", "true", lambda v: v.astype(bool), "all"),
    ("paper_obstacles", "r2_avoidance_steps", "0 (no body at all)", lambda v: v == 0, "all"),
    ("paper_obstacles", "r1_episodes", "exactly 1", lambda v: v == 1, "all"),
    ("paper_obstacles", "r3_episodes", "exactly 1", lambda v: v == 1, "all"),
    ("paper_obstacles", "body_switches", "0", lambda v: v == 0, "all"),
    ("paper_obstacles", "heading_error_avoiding", "< pi/2 rad", lambda v: v < np.pi / 2, "all"),
    ("paper_obstacles", "min_gap_obstacle", "> 0.01 m", lambda v: v > 0.01, "all"),
    ("paper_obstacles", "min_gap_robot", "> 0 m", lambda v: v > 0.0, "all"),
    ("paper_obstacles", "error_30s", "< 0.02 m", lambda v: v < TOL, "all"),
    ("paper_obstacles", "error_60s", "< 0.01 m", lambda v: v < 0.01, "all"),
]
MEASURE = {"paper_diamond": diamond_criteria, "paper_obstacles": obstacles_criteria}


def check(seeds=20, progress=False, **params):
    """Run both experiments on seeds 0 .. seeds-1 (progress bars with `progress`); returns rows
    (dicts) of the pass/fail table."""
    measured = {name: fn(rollout(name, np.arange(seeds), progress, **params)) for name, fn in MEASURE.items()}
    rows = []
    for scenario, key, threshold, ok, need in CRITERIA:
        value = np.asarray(measured[scenario][key])
        passed = np.asarray(ok(value), bool)
        required = len(passed) if need == "all" else int(np.ceil(need * len(passed)))
        numeric = value.astype(float)
        rows.append({"scenario": scenario, "criterion": key, "threshold": threshold,
                     "min": float(numeric.min()), "median": float(np.median(numeric)), "max": float(numeric.max()),
                     "seeds_passed": int(passed.sum()), "seeds": int(len(passed)), "pass": bool(passed.sum() >= required)})
    return rows


def format_check(rows):
    """The pass/fail table as text."""
    head = f"{'scenario':16s} {'criterion':28s} {'threshold':22s} {'min':>9s} {'median':>9s} {'max':>9s}  seeds   result"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['scenario']:16s} {r['criterion']:28s} {r['threshold']:22s} {r['min']:9.4g} {r['median']:9.4g} "
                     f"{r['max']:9.4g}  {r['seeds_passed']:>2d}/{r['seeds']:<3d} {'PASS' if r['pass'] else 'FAIL'}")
    return "\n".join(lines)


def write_check(rows, out):
    """out/criteria.json (the table), written atomically."""
    Path(out).mkdir(parents=True, exist_ok=True)
    atomic_write(Path(out) / "criteria.json", json.dumps(rows, indent=2) + "\n")
