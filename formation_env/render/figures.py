"""The paper's Figs. 6-7 (Benzerrouk et al., IROS 2010) panels (b)-(d) re-made from simulation;
robot slot i is the paper's robot i + 1 ("R1", ...). matplotlib (Agg) is imported when drawing."""

from __future__ import annotations

import csv
import functools
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..evaluation.metrics import CONVERGE_EPSILON
from .pygame_renderer import INFLUENCE_MARGIN, robot_colour
from .recording import _temp_beside
from .viewer import make_rollout

# scenario -> instants (s) at which panel (b) draws the robots and the structure.
EXPERIMENTS = {"paper_diamond": (0.0, 20.0, 40.0, 55.0, 90.0), "paper_obstacles": (0.0, 8.0, 16.0, 30.0, 60.0)}
MODE_CODES = {"idle": -1, "attraction": 0, "avoidance": 1}  # mode (T, N) int; -2: robot absent
ABSENT = -2
# body (T, N) int: the world obstacle slot avoided (>= 0), or one of these.
NO_BODY, BODY_ROBOT, BODY_CLUSTER = -1, -2, -3
LYAPUNOV_FLOOR = 1e-12  # rad^2: V is drawn clipped to this (it reaches ~1e-30 once aligned)
LANE = 0.03  # axes fraction: height of each robot's avoidance bar in panels (c) and (d)
CONVERGED = CONVERGE_EPSILON  # m: the "formation reached" line drawn on panel (c)


@dataclass
class ExperimentTrace:
    """One recorded episode: T samples (t = 0, dt, ...), N robot slots, K node slots, M obstacles.

    t (T,) s; present (T, N) bool; pose (T, N, 3) m, m, rad; error (T, N) m to the node and
    lyapunov (T, N) rad^2 (nan when absent, without a node or unreported); mode (T, N) int
    (MODE_CODES or ABSENT); body (T, N) int (obstacle slot, NO_BODY, BODY_ROBOT, BODY_CLUSTER);
    target (T, 3) (x m, y m, theta rad); node_pos (T, K, 2) m; node_mask (T, K) bool;
    robot_radius (N,) m; obstacles (M, 3) live (x, y, radius) m; influence_radius (M,) m =
    R_O + max R_R + Delta; joins [(slot, t s)] after t = 0; reshapes [t s]."""

    scenario: str
    seed: int
    t: np.ndarray
    present: np.ndarray
    pose: np.ndarray
    error: np.ndarray
    lyapunov: np.ndarray
    mode: np.ndarray
    body: np.ndarray
    target: np.ndarray
    node_pos: np.ndarray
    node_mask: np.ndarray
    robot_radius: np.ndarray
    obstacles: np.ndarray
    influence_radius: np.ndarray
    joins: list = field(default_factory=list)
    reshapes: list = field(default_factory=list)

    def avoidance_intervals(self):
        """[(slot, t_start s, t_end s, body)]: maximal runs of samples in which robot `slot`
        avoids the same body (see `body`), ordered by start time."""
        out = []
        off = min(NO_BODY, BODY_ROBOT, BODY_CLUSTER) - 1  # a code no avoided body has
        for i in range(self.mode.shape[1]):
            code = np.where(self.mode[:, i] == MODE_CODES["avoidance"], self.body[:, i], off)
            edges = np.flatnonzero(np.diff(code)) + 1
            for a, b in zip(np.r_[0, edges], np.r_[edges, len(code)]):
                if code[a] != off:
                    out.append((i, float(self.t[a]), float(self.t[b - 1]), int(code[a])))
        return sorted(out, key=lambda r: (r[1], r[0]))


def _sample(rollout):
    """The trace fields (ExperimentTrace names, plus "formation" index) of the state now."""
    sim = rollout.sim
    n = sim.present.shape[1]
    present = sim.present[0].copy()
    has = present & (sim.assigned[0] >= 0)
    lyap, mode, body = np.full(n, np.nan), np.full(n, ABSENT), np.full(n, NO_BODY)
    mode[present] = MODE_CODES["idle"]
    for agent, info in rollout.overlay.items():
        i = int(agent.rsplit("_", 1)[-1])
        mode[i] = MODE_CODES.get(info["mode"], MODE_CODES["idle"])
        lyap[i] = info["lyapunov"]
        if info["mode"] == "avoidance":
            avoided = BODY_ROBOT if info["body_kind"] == "robot" else info["obstacle"]
            body[i] = BODY_CLUSTER if avoided is None else avoided
    return {"t": float(sim.time[0]), "present": present, "pose": sim.world.pose[0].copy(),
            "error": np.where(has, sim.distance_error[0], np.nan), "lyapunov": np.where(has, lyap, np.nan),
            "mode": mode, "body": body, "target": sim.target[0, :3].copy(), "node_pos": sim.node_pos[0].copy(),
            "node_mask": sim.node_mask[0].copy(), "formation": int(sim.formation_index[0])}


def run_experiment(scenario, seed=0, policy="reference"):
    """One full episode of `policy` (see `viewer.make_rollout`) on `scenario` with `seed`, as an `ExperimentTrace`."""
    import formation_env

    env = formation_env.parallel_env(scenario)
    try:
        rollout = make_rollout(env, policy).reset(seed)
        rows = [_sample(rollout)]
        while not rollout.done:
            rollout.step()
            rows.append(_sample(rollout))
        wd = rollout.sim.world
        live = np.flatnonzero(wd.obstacle_mask[0])
        obstacles = np.column_stack([wd.obstacle_pos[0, live], wd.obstacle_radius[0, live]])
        delta = getattr(getattr(rollout.policy, "params", None), "delta", INFLUENCE_MARGIN)
        radius = wd.radius[0].copy()
    finally:
        env.close()
    cols = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    t, present, formation = cols["t"], cols["present"], cols.pop("formation")
    joins = [(int(i), float(t[np.argmax(present[:, i])])) for i in range(present.shape[1])
             if present[:, i].any() and not present[0, i]]  # robots absent at t = 0 that appear later
    reshapes = [float(t[k]) for k in np.flatnonzero(np.diff(formation) != 0) + 1]
    return ExperimentTrace(scenario=env.scenario.name, seed=seed, **cols, robot_radius=radius, obstacles=obstacles,
                           influence_radius=obstacles[:, 2] + radius.max() + delta, joins=joins, reshapes=reshapes)


def _replace_into(path, write):
    tmp = _temp_beside(path)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _cell(x):
    if isinstance(x, (float, np.floating)):
        return "" if not math.isfinite(x) else f"{float(x):.9g}"
    return str(x)


def write_csv(path, header, rows):
    """Write `rows` (iterables of numbers / strings; nan as an empty cell) under `header`."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows([[_cell(x) for x in row] for row in rows])
    return _replace_into(Path(path), lambda tmp: tmp.write_text(buf.getvalue()))


def _robots(tr):
    return range(tr.present.shape[1])


def trajectories_table(tr):
    """Header and rows of panel (b): t, target_x, target_y, target_theta, robot_i_x, robot_i_y,
    robot_i_theta for each slot i, node_k_x, node_k_y for each node slot k (empty when absent)."""
    header = ["t", "target_x", "target_y", "target_theta"]
    header += [f"robot_{i}_{c}" for i in _robots(tr) for c in ("x", "y", "theta")]
    header += [f"node_{k}_{c}" for k in range(tr.node_pos.shape[1]) for c in ("x", "y")]
    pose = np.where(tr.present[..., None], tr.pose, np.nan).reshape(len(tr.t), -1)
    nodes = np.where(tr.node_mask[..., None], tr.node_pos, np.nan).reshape(len(tr.t), -1)
    return header, np.column_stack([tr.t, tr.target, pose, nodes]).tolist()


def obstacles_table(tr):
    """Header and rows: obstacle, x, y, radius, influence_radius (m)."""
    rows = [[j, *map(float, ob), float(r)] for j, (ob, r) in enumerate(zip(tr.obstacles, tr.influence_radius))]
    return ["obstacle", "x", "y", "radius", "influence_radius"], rows


def error_table(tr):
    """Header and rows of panel (c): t, robot_i_error (m) for each slot, then robot_i_mode
    ("attraction" | "avoidance" | "idle"; empty when absent)."""
    names = {v: k for k, v in MODE_CODES.items()}
    header = ["t"] + [f"robot_{i}_error" for i in _robots(tr)] + [f"robot_{i}_mode" for i in _robots(tr)]
    rows = [[t, *err, *(names.get(int(m), "") for m in mode)] for t, err, mode in zip(tr.t, tr.error, tr.mode)]
    return header, rows


def lyapunov_table(tr):
    """Header and rows of panel (d): t, robot_i_lyapunov (rad^2) for each slot."""
    return ["t"] + [f"robot_{i}_lyapunov" for i in _robots(tr)], np.column_stack([tr.t, tr.lyapunov]).tolist()


def body_name(code):
    """"obstacle <j>", "robot" or "cluster" for a `body` code."""
    return {BODY_ROBOT: "robot", BODY_CLUSTER: "cluster"}.get(code, f"obstacle {code}")


def events_table(tr):
    """Header and rows: event ("join" | "reshape" | "avoidance"), robot (slot; empty: reshape),
    t_start, t_end (s; equal for an instant), body ("obstacle <j>" | "robot" | "cluster")."""
    rows = [["join", i, t, t, ""] for i, t in tr.joins] + [["reshape", "", t, t, ""] for t in tr.reshapes]
    rows += [["avoidance", i, a, b, body_name(c)] for i, a, b, c in tr.avoidance_intervals()]
    return ["event", "robot", "t_start", "t_end", "body"], sorted(rows, key=lambda r: r[2])


def _rgb(slot):
    return tuple(c / 255.0 for c in robot_colour(slot))


def _label(slot):
    return f"R{slot + 1} (robot_{slot})"


def _draw_structure(ax, tr, k):
    """The virtual structure at sample k: target, nodes and their polygon."""
    nodes = tr.node_pos[k][tr.node_mask[k]]
    tx, ty = tr.target[k, :2]
    order = np.argsort(np.arctan2(nodes[:, 1] - ty, nodes[:, 0] - tx))
    ring = nodes[np.r_[order, order[:1]]]
    ax.plot(ring[:, 0], ring[:, 1], color="0.55", lw=0.8, ls="--", zorder=2)
    ax.plot(nodes[:, 0], nodes[:, 1], "o", mfc="none", mec="0.35", ms=5, zorder=2)
    ax.plot(tx, ty, "+", color="k", ms=7, zorder=2)
    ax.annotate(f"t = {tr.t[k]:.0f} s", (tx, ty + 0.3), ha="center", fontsize=7, color="0.3")


def plot_trajectories(ax, tr, instants):
    """Panel (b): paths, robots (disks) and structure at `instants` (s), obstacles."""
    from matplotlib.patches import Circle

    for (x, y, r), r_i in zip(tr.obstacles, tr.influence_radius):
        ax.add_patch(Circle((x, y), r, color="0.3", zorder=3))
        ax.add_patch(Circle((x, y), r_i, fill=False, ls=":", ec="0.4", zorder=3))
    for k in sorted({int(min(np.searchsorted(tr.t, s - 1e-9), len(tr.t) - 1)) for s in instants}):
        _draw_structure(ax, tr, k)
        for i in np.flatnonzero(tr.present[k]):
            ax.add_patch(Circle(tr.pose[k, i, :2], tr.robot_radius[i], fc=_rgb(i) + (0.35,), ec=_rgb(i), zorder=4))
    for i in _robots(tr):
        xy = tr.pose[tr.present[:, i], i, :2]
        if len(xy):
            ax.plot(xy[:, 0], xy[:, 1], color=_rgb(i), lw=1.2, label=_label(i), zorder=5)
            ax.plot(*xy[0], "s", color=_rgb(i), ms=4, zorder=5)
    ax.plot(tr.target[:, 0], tr.target[:, 1], color="k", lw=0.6, alpha=0.5, label="main target")
    ax.set(aspect="equal", xlabel="X (m)", ylabel="Y (m)")
    # Outside the axes: inside it would cover the start of some path.
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)


def _time_axes(ax, tr, ylabel, ylim):
    """Axes of panels (c) and (d), with joins as vertical lines and each robot's avoidance as a
    faint full-height span plus a solid bar in its own lane along the top (spans overlap)."""
    for i, t in tr.joins:
        ax.axvline(t, color=_rgb(i), ls="--", lw=1)
        ax.annotate(f"R{i + 1} added (t = {t:.0f} s)", (t, 0.8), xycoords=("data", "axes fraction"),
                    ha="right", va="top", fontsize=7, rotation=90)
    labelled = set()
    for i, a, b, code in tr.avoidance_intervals():
        # One sample lasts dt: widen by it so that a single-sample episode is still visible.
        b = b + (tr.t[1] - tr.t[0] if len(tr.t) > 1 else 0.0)
        label = None if i in labelled else f"R{i + 1} avoiding"
        labelled.add(i)
        ax.axvspan(a, b, color=_rgb(i), alpha=0.08, lw=0)
        top = 1.0 - LANE * i
        ax.axvspan(a, b, ymin=top - LANE, ymax=top, color=_rgb(i), alpha=0.7, lw=0, label=label)
    ax.set(xlabel="t (s)", ylabel=ylabel, xlim=(tr.t[0], tr.t[-1]), ylim=ylim)
    ax.legend(fontsize=7)


def plot_errors(ax, tr):
    """Panel (c): distance error e_i(t) (m) of each robot to its node."""
    for i in _robots(tr):
        ax.plot(tr.t, tr.error[:, i], color=_rgb(i), lw=1, label=_label(i))
    ax.axhline(CONVERGED, color="0.5", lw=0.6, ls=":")
    # Headroom above the curves for the avoidance lanes along the top.
    _time_axes(ax, tr, "distance to node (m)", (0.0, 1.15 * max(float(np.nanmax(tr.error, initial=0.0)), CONVERGED)))


def plot_lyapunov(ax, tr):
    """Panel (d): V_i(t) = theta~_i^2 / 2 (rad^2), log scale clipped at LYAPUNOV_FLOOR."""
    for i in _robots(tr):
        ax.semilogy(tr.t, np.maximum(tr.lyapunov[:, i], LYAPUNOV_FLOOR), color=_rgb(i), lw=0.8, label=_label(i))
    # V <= pi^2 / 2 ~ 4.9; the room above is for the lanes.
    _time_axes(ax, tr, r"$V = \tilde\theta^2/2$ (rad$^2$, floor 1e-12)", (LYAPUNOV_FLOOR / 2, 1e3))


def write_experiment(tr, out_dir, instants):
    """The files of one experiment <s> in `out_dir`, returned as Paths: <s>_b_trajectories.csv,
    <s>_b_obstacles.csv, <s>_c_distance_error.csv, <s>_d_lyapunov.csv, <s>_events.csv (from the
    *_table functions, in this order), then <s>_b_trajectories.png, <s>_c_distance_error.png and
    <s>_d_lyapunov.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out, stem = Path(out_dir), tr.scenario
    tables = {"b_trajectories": trajectories_table, "b_obstacles": obstacles_table,
              "c_distance_error": error_table, "d_lyapunov": lyapunov_table, "events": events_table}
    written = [write_csv(out / f"{stem}_{name}.csv", *table(tr)) for name, table in tables.items()]
    panels = [("b_trajectories", plot_trajectories, (tr, instants), (7.0, 4.5), "(b) real trajectories"),
              ("c_distance_error", plot_errors, (tr,), (6.4, 3.6), "(c) distance error to the node"),
              ("d_lyapunov", plot_lyapunov, (tr,), (6.4, 3.6), "(d) Lyapunov function")]
    for name, plot, args, size, title in panels:
        fig, ax = plt.subplots(figsize=size)
        try:
            plot(ax, *args)
            ax.set_title(f"{stem}, seed {tr.seed}: {title}", fontsize=9)
            save = functools.partial(fig.savefig, format="png", dpi=120, bbox_inches="tight")
            written.append(_replace_into(out / f"{stem}_{name}.png", save))
        finally:
            plt.close(fig)
    return written


def paper_figures(out_dir, seed=0, policy="reference"):
    """Re-make the paper's Fig. 6 (paper_diamond) and Fig. 7 (paper_obstacles) panels in `out_dir`
    from one full episode each (90 s and 60 s, every dt = 0.05 s) of `policy` (see
    `viewer.make_rollout`) with `seed`; returns the Paths written. Per experiment, atomically:
    the CSVs of `write_experiment` (a header row, nan as an empty cell) and the panels' PNGs."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for scenario, instants in EXPERIMENTS.items():
        written += write_experiment(run_experiment(scenario, seed, policy), out, instants)
    return written
