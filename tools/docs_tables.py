"""Markdown tables of the docs, rendered from the code so the two cannot disagree.

Each `docs/*.md` file may hold generated sections between

    <!-- BEGIN GENERATED: name -->
    <!-- END GENERATED: name -->

where `name` is a key of `SECTIONS`. `python -m tools.docs_tables` rewrites every such
section in place; `--check` only reports stale sections (exit status 1). tests/test_docs.py fails
when a section differs from what this module renders now.

The dataclasses carry no units, so `FIELD_DOCS` holds unit, meaning and source per field; a
field missing there is rendered with unit "?" and flagged by `undocumented_fields()`.
"""

from __future__ import annotations

import dataclasses
import math
import re
import sys
from pathlib import Path

from formation_env.scenarios.loader import _split  # the loader's reading of annotations

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

DOCS = Path(__file__).resolve().parent.parent / "docs"
_MARKER = re.compile(r"(<!-- BEGIN GENERATED: (\w+) -->\n)(.*?)(<!-- END GENERATED: \2 -->)", re.S)

# --- per-field documentation --------------------------------------------------------------
# class name -> field -> (unit, description, source). "" source = none needed (a plain switch).
_PAPER = "paper: v_T = 4.2 cm/s in its experiments"
_KHEPERA = "Khepera III (the paper's robot): 13 cm diameter"
FIELD_DOCS = {
    "ScenarioBase": {
        "name": ("", "scenario name, used in error messages", ""),
        "description": ("", "one-line summary", ""),
        "dt": ("s", "control period: one `step` advances the world by dt", "our choice: 20 Hz (the paper gives no sampling period)"),
        "duration": ("s", "episode length: truncation after round(duration / dt) steps", ""),
        "max_cycles": ("steps", "truncation after this many steps; replaces duration when set", ""),
        "v_max": ("m/s", "top linear speed, the scale of action a[0]", "our choice: about 3.6 v_T and 37 % of the Khepera III top speed (about 0.4 m/s)"),
        "omega_max": ("rad/s", "top turn rate, the scale of action a[1]", "our choice: below the Khepera III turn-in-place limit (about 8.8 rad/s)"),
        "allow_reverse": ("", "a[0] maps to v in [-v_max, v_max] instead of [0, v_max]", ""),
        "arena": ("m", "walls (x_min, x_max, y_min, y_max); none = unbounded floor", ""),
        "assignment": ("", "robot-to-node assignment: priority (paper's Algorithm 1), optimal (minimum total distance) or fixed (robot i to node i)", "paper, Algorithm 1"),
        "hysteresis": ("m", "priority assignment: a robot's previous node counts as this much nearer (against swap chatter)", "our choice (not in the paper)"),
        "structure_feedback": ("1/m", "formation feedback (Ren & Beard 2004): the main target runs at (v_T, omega_T) / (1 + k e), e the mean distance error of the robots with a node; 0: off, as in every bundled scenario and suite", "our option (not in the paper)"),
        "observed_obstacles": ("count", "nearest obstacles in each observation (zero-padded)", ""),
        "observed_robots": ("count", "nearest other robots in each observation (zero-padded)", ""),
        "sensing_range": ("m", "obstacles and robots whose surface gap exceeds this are not observed: their slots read as padding (docs/sensing.md); inf: all are", ""),
        "lidar": ("", "a lidar on every robot: table `lidar = { beams, range, fov, noise }`, see LidarSpec; none: no lidar fields", ""),
        "observe_walls": ("", "add the gap and direction to the nearest arena wall to each observation (needs an arena)", ""),
        "pose_noise": ("m, rad", "Gaussian error of each robot's belief of its own pose, new each step: table `{ position, heading }` (see PoseNoiseSpec) or a number, the position's alone; every egocentric entry is seen from the believed pose (docs/sensing.md); none: exact", ""),
        "observation_noise": ("m", "standard deviation of the Gaussian error on each observed obstacle's and robot's position (each axis, each slot, each step); 0: exact", ""),
        "actuation_noise": ("m/s, rad/s", "Gaussian error added to the commanded (v, omega) before physics: table `{ v, omega }` (see ActuationNoiseSpec); the result is kept within the robot's limits; none: exact", ""),
        "observation_delay": ("steps", "the policy sees the observation of this many engine steps ago (the first one repeated at the start); 0: none", ""),
        "comm_range": ("m", "robots whose centres are farther apart do not hear each other: node choices (priority assignment) and robot-slot positions are the last ones heard (docs/sensing.md); inf: all hear all", ""),
        "min_separation": ("m", "least centre distance between robots drawn for t = 0 (never below the sum of their radii)", ""),
        "reward": ("", "reward weights: table `[reward]`, see RewardWeights", ""),
    },
    "Scenario": {
        "robots": ("", "robot slots: `[[robots]]` tables, see RobotSpec", ""),
        "obstacles": ("", "circular obstacles: `[[obstacles]]` tables, see ObstacleSpec", ""),
        "structure": ("", "the virtual structure: table `[structure]`, see StructureSpec", ""),
    },
    "RandomScenario": {
        "name": ("", "scenario name", ""),
        "num_robots": ("count", "robots, all present from t = 0; the formation has as many nodes", ""),
        "num_obstacles": ("count", "static obstacles placed near the main target's path", ""),
        "shape": ("", "formation shape; triangle needs 3 robots, diamond and square 4", ""),
        "spacing": ("m", "distance between neighbouring nodes", ""),
        "trajectory": ("", "main-target path: stationary, line, arc, waypoints, or any (line, arc or waypoints drawn per episode)", ""),
        "speed": ("m/s", "main-target speed v_T", _PAPER),
        "turn_rate": ("rad/s", "arc: abs(omega_T), sign drawn per episode; waypoints: max_turn_rate", ""),
        "obstacle_radius": ("m", "obstacle radii drawn uniformly from [low, high]", ""),
        "corridor": ("m", "obstacle centres lie within this lateral distance of the main target's path", ""),
        "min_gap": ("m", "least surface gap between two obstacles", ""),
        "final_clearance": ("m", "least surface gap between an obstacle and a robot on a node over the last 10 % of the episode (0: unchecked)", ""),
        "robot_radius": ("m", "radius of every robot", _KHEPERA),
        "min_separation": ("m", "least centre distance between robots at t = 0", "our choice, as in the bundled scenarios"),
    },
    "RewardWeights": {
        "distance": ("1/m", "weight of the distance e_i to the assigned node", ""),
        "collision": ("1/event", "weight of each contact event that started this step", ""),
        "contact": ("1/step", "weight of touching a robot, an obstacle or a wall", ""),
        "turning": ("1", "weight of abs(omega_i) / omega_max", ""),
        "precision": ("1", "weight of the bonus exp(-e_i / precision_scale), peaked on the node (0: off)", "our choice, for RL"),
        "precision_scale": ("m", "length scale of the precision bonus", "the 2 cm convergence threshold"),
        "proximity": ("1", "weight of the penalty max(0, 1 - gap / proximity_margin) for coming close to a body (0: off)",
                      "our choice, for RL (CrowdNav's discomfort distance)"),
        "proximity_margin": ("m", "surface gap from which the proximity penalty starts", "our choice"),
        "per_second": ("", "multiply the reward by dt, so a return integrates over time", ""),
        "approach": ("1", "weight of the bonus exp(-e_i / 0.1 m), peaked on the node (0: off)",
                     "the score's mean-error scale (docs/scoring.md)"),
    },
    "RobotSpec": {
        "x": ("m", "start (or join) x: a number, or [low, high] drawn uniformly", ""),
        "y": ("m", "start (or join) y: a number, or [low, high] drawn uniformly", ""),
        "heading": ("rad", "start heading: a number, or [low, high] drawn uniformly", ""),
        "priority": ("", "Algorithm 1 rank, 1 = highest, distinct; default: slot order (1, 2, ...)", "paper, Algorithm 1"),
        "joins_at": ("s", "time the robot appears (it waits while its spawn point is occupied)", ""),
        "leaves_at": ("s", "time the robot breaks down and leaves for good", ""),
        "radius": ("m", "body radius", _KHEPERA),
    },
    "ObstacleSpec": {
        "x": ("m", "centre x at t = 0", ""),
        "y": ("m", "centre y at t = 0", ""),
        "radius": ("m", "radius", ""),
        "vx": ("m/s", "constant velocity, x", ""),
        "vy": ("m/s", "constant velocity, y", ""),
    },
    "StructureSpec": {
        "start": ("m, m, rad", "main target's start pose [x, y, theta]", ""),
        "trajectory": ("", "main target's motion, see TrajectorySpec", ""),
        "formation": ("", "formation at t = 0, see FormationSpec", ""),
        "reshapes": ("", "shape changes: list of {time, formation}, see Reshape", ""),
    },
    "TrajectorySpec": {
        "kind": ("", "stationary, line (straight on), arc (constant turn_rate) or waypoints", ""),
        "speed": ("m/s", "main-target speed v_T (ignored for stationary)", _PAPER),
        "turn_rate": ("rad/s", "omega_T of an arc (ignored otherwise)", ""),
        "waypoints": ("m", "waypoints: [[x, y], ...] visited in order, then straight on", ""),
        "max_turn_rate": ("rad/s", "waypoints: bound on abs(omega_T) while steering", ""),
    },
    "FormationSpec": {
        "shape": ("", "line, column, triangle, diamond, wedge, square, polygon, circle or grid", ""),
        "spacing": ("m", "distance between neighbouring nodes (side of the square)", ""),
        "num_nodes": ("count", "nodes of line, column, wedge, polygon, circle, grid (required for those)", ""),
        "nodes": ("m, rad", "custom nodes [[D, Phi], ...] instead of a shape; Phi from the main target's heading", "paper, (D_i, Phi_i)"),
    },
    "LidarSpec": {
        "beams": ("count", "rays, evenly spread over fov centred on the heading (angles: docs/sensing.md)", ""),
        "range": ("m", "maximum reading: what a ray that meets nothing nearer reads", ""),
        "fov": ("rad", "field of view in (0, 2π]; 2π: a full circle", ""),
        "noise": ("m", "standard deviation of the Gaussian error on each reading that meets something, then clipped to [0, range]; 0: exact", ""),
    },
    "PoseNoiseSpec": {
        "position": ("m", "standard deviation of the believed x and of the believed y (each)", ""),
        "heading": ("rad", "standard deviation of the believed heading", ""),
    },
    "ActuationNoiseSpec": {
        "v": ("m/s", "standard deviation of the error on the linear speed", ""),
        "omega": ("rad/s", "standard deviation of the error on the turn rate", ""),
    },
    "Reshape": {
        "time": ("s", "when the structure takes the new formation", ""),
        "formation": ("", "the new formation, see FormationSpec", ""),
    },
}

# Constants that are not scenario fields: (module, name, unit, meaning).
CONSTANTS = (
    ("formation_env.scenarios.spec", "KHEPERA_RADIUS", "m", "default robot radius (Khepera III)"),
    ("formation_env.scenarios.spec", "NODE_SPEED_MARGIN", "1", "kappa: every node must move at <= kappa * v_max, checked on construction (our choice)"),
    ("formation_env.scenarios.spec", "PLACEMENT_TRIES", "count", "draws per robot before placement fails"),
    ("formation_env.scenarios.procedural", "LAYOUT_TRIES", "count", "random scenario: redraws before it gives up"),
    ("formation_env.sim.structure", "WAYPOINT_GAIN", "1/s", "heading gain of the waypoint follower (before its turn-rate bound)"),
    ("formation_env.sim.structure", "WAYPOINT_REACHED", "m", "a waypoint nearer than this counts as passed"),
    ("formation_env.sim.world", "CONTACT_GAP", "m", "bodies closer than this are touching"),
    ("formation_env.sim.world", "PROJECTION_PASSES", "count", "overlap projection passes per step, at most"),
    ("formation_env.render.pygame_renderer", "INFLUENCE_MARGIN", "m", "drawing only: dashed influence circle = R_O + R_R + this"),
)

# --- formatting helpers -------------------------------------------------------------------


def _cell(text):
    return str(text).replace("|", "\\|").replace("\n", " ")


def _table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _value(v):
    """A default as it would be written in TOML (pi shown as the symbol)."""
    if v is None:
        return "none (omit the key)"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        if abs(abs(v) - math.pi) < 1e-15:
            return "π" if v > 0 else "-π"
        return repr(v)
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return repr(v)


def _default(f):
    if f.default is not dataclasses.MISSING:
        return f"`{_value(f.default)}`"
    if f.default_factory is not dataclasses.MISSING:
        return "all defaults"
    return "required"




def toml_type(annotation):
    """A dataclass annotation (string) in TOML words: `tuple[float, float] | float` -> ..."""
    tp = annotation.strip()
    options = [o for o in _split(tp, "|") if o != "None"]
    if len(options) > 1:
        return " or ".join(toml_type(o) for o in options)
    tp = options[0]
    simple = {"float": "number", "int": "integer", "bool": "boolean", "str": "string"}
    if tp in simple:
        return simple[tp]
    if tp.startswith("tuple["):
        inner = _split(tp[6:-1], ",")
        if len(inner) == 2 and inner[1] == "...":
            return f"array of {toml_type(inner[0])}"
        if len(set(inner)) == 1:
            return f"[{len(inner)} × {toml_type(inner[0])}]"
        return "[" + ", ".join(toml_type(t) for t in inner) + "]"
    if tp.endswith("Spec") or tp in ("Reshape", "RewardWeights"):
        return f"table ({tp})"
    return tp


def _classes():
    from formation_env.scenarios import (ActuationNoiseSpec, FormationSpec, LidarSpec, ObstacleSpec, PoseNoiseSpec,
                                         RandomScenario, Reshape, RewardWeights, RobotSpec, Scenario, ScenarioBase,
                                         StructureSpec, TrajectorySpec)

    return {c.__name__: c for c in (ScenarioBase, Scenario, RandomScenario, RewardWeights, RobotSpec, ObstacleSpec,
                                     StructureSpec, TrajectorySpec, FormationSpec, Reshape, LidarSpec, PoseNoiseSpec,
                                     ActuationNoiseSpec)}


def _own_fields(cls):
    """Fields `cls` adds to its dataclass bases or whose default it changes."""
    base_fields = {}
    for base in cls.__mro__[1:]:
        if dataclasses.is_dataclass(base):
            base_fields.update({f.name: f for f in dataclasses.fields(base)})
    out = []
    for f in dataclasses.fields(cls):
        b = base_fields.get(f.name)
        if b is None or b.default != f.default:
            out.append(f)
    return out


def field_table(cls_name, with_source=False):
    """Markdown table of one scenario dataclass: field, type, unit, default, meaning (source)."""
    cls = _classes()[cls_name]
    docs = FIELD_DOCS.get(cls_name, {})
    header = ["field", "type", "unit", "default", "meaning"] + (["source"] if with_source else [])
    rows = []
    for f in _own_fields(cls):
        unit, desc, source = docs.get(f.name, ("?", "(undocumented)", ""))
        row = [f"`{f.name}`", toml_type(f.type), unit, _default(f), desc]
        rows.append(row + ([source] if with_source else []))
    return _table(header, rows)


def undocumented_fields():
    """[(class, field)] of scenario dataclass fields without an entry in FIELD_DOCS."""
    return [(name, f.name) for name, cls in _classes().items() for f in _own_fields(cls)
            if f.name not in FIELD_DOCS.get(name, {})]


# --- sections -----------------------------------------------------------------------------

_FRAME = {"x": "robot", "y": "robot", "vx": "robot", "vy": "robot", "cos": "relative", "sin": "relative",
          "wall_cos": "robot", "wall_sin": "robot"}


def observation_table(obstacles=4, robots=4, beams=0, walls=False, first=0):
    """The per-robot observation, field by field, from `ObservationLayout.fields()`, from entry
    `first` on."""
    from formation_env.sim.observations import ObservationLayout

    layout = ObservationLayout(obstacles=obstacles, robots=robots, beams=beams, walls=walls)
    rows = []
    for (index, name, unit, desc), bounds in list(zip(layout.fields(), layout.field_bounds()))[first:]:
        frame = _FRAME.get(name) or _FRAME.get(name.rsplit("_", 1)[-1], "-")
        low, high = (b if isinstance(b, str) else f"{b:g}" for b in bounds)
        rows.append([index, f"`{name}`", unit, frame, low, high, desc])
    return _table(["index", "name", "unit", "frame", "low", "high", "description"], rows)


def sensing_table():
    """The sensing fields after the slots (4 obstacle and 4 robot slots, 3 lidar beams, walls)."""
    from formation_env.sim.observations import ObservationLayout

    return observation_table(4, 4, beams=3, walls=True, first=ObservationLayout(4, 4).size)


def feature_table():
    """The network features (policies.features): the head, one neighbour slot's block, then the
    sensing features where the layout has them."""
    from formation_env.policies.features import HEAD_FEATURES, LIDAR_FEATURE, NEIGHBOUR_FEATURES, SIGNED_FEATURES, WALL_FEATURES

    rows = [[k, f"`{name}`", "head", formula] for k, (name, formula) in enumerate(HEAD_FEATURES)]
    start = len(HEAD_FEATURES)
    rows += [[f"{start}+8s+{k}", f"`{{obstacle,robot}}S_{name}`", "slot s", formula]
             for k, (name, formula) in enumerate(NEIGHBOUR_FEATURES)]
    end = f"{start}+8S"  # S: the slots, obstacles and robots
    rows += [[f"{end}+k", f"`{LIDAR_FEATURE[0]}k`", "lidar beam k (if set)", LIDAR_FEATURE[1]]]
    rows += [[f"{end}+B+{k}", f"`{name}`", "nearest wall (if set)", formula] for k, (name, formula) in enumerate(WALL_FEATURES)]
    rows += [[f"{end}+B+4W+{k}", f"`{name}`", "set 2 only", formula] for k, (name, formula) in enumerate(SIGNED_FEATURES)]
    return _table(["index", "name", "part", "formula"], rows)


# (block, repeat, fields (name, unit)) of `state_vector`, in order; all world frame.
STATE_BLOCKS = (
    ("robot slot", "N", (("present", "1"), ("x", "m"), ("y", "m"), ("cos theta", "1"), ("sin theta", "1"),
                         ("v", "m/s"), ("omega", "rad/s"))),
    ("node", "K", (("exists", "1"), ("x", "m"), ("y", "m"), ("vx", "m/s"), ("vy", "m/s"))),
    ("main target", "1", (("x", "m"), ("y", "m"), ("cos theta_T", "1"), ("sin theta_T", "1"), ("v_T", "m/s"),
                          ("omega_T", "rad/s"))),
    ("obstacle slot", "M", (("exists", "1"), ("x", "m"), ("y", "m"), ("radius", "m"), ("vx", "m/s"), ("vy", "m/s"))),
    ("progress", "1", (("step / max_cycles", "1"),)),
)


def state_offsets(dims):
    """{block: (start, repeat, width)} of `state_vector` for scenario dims (N, M, K, ...)."""
    n, m, k = dims[:3]
    count = {"N": n, "M": m, "K": k, "1": 1}
    out, start = {}, 0
    for block, rep, flds in STATE_BLOCKS:
        out[block] = (start, count[rep], len(flds))
        start += count[rep] * len(flds)
    return out


def state_table():
    """The global `state()` layout, block by block, with symbolic offsets."""
    rows, offset = [], []
    for block, rep, flds in STATE_BLOCKS:
        start = " + ".join(offset) or "0"
        names = ", ".join(f"{n} ({u})" for n, u in flds)
        rows.append([start, block, rep, len(flds), names])
        offset.append(f"{len(flds)}{rep}" if rep != "1" else str(len(flds)))
    total = " + ".join(offset)
    return _table(["offset", "block", "repeat", "width", "fields (unit)"], rows) + f"\nLength: {total}.\n"


def units_tables():
    """Units and defaults of every top-level scenario field, the reward weights and constants."""
    parts = []
    for name, title in (("ScenarioBase", "Every scenario (`ScenarioBase`)"),
                        ("Scenario", "Explicit scenarios (`Scenario`), besides the above"),
                        ("RandomScenario", "The `random` scenario (`RandomScenario`), besides or instead of the above"),
                        ("RewardWeights", "Reward weights (`RewardWeights`, TOML table `[reward]`)")):
        parts.append(f"#### {title}\n\n" + field_table(name, with_source=True))
    import importlib

    rows = []
    for module, const, unit, meaning in CONSTANTS:
        rows.append([f"`{const}`", f"`{module}`", unit, _value(getattr(importlib.import_module(module), const)), meaning])
    parts.append("#### Constants (not scenario fields)\n\n" + _table(["name", "module", "unit", "value", "meaning"], rows))
    return "\n".join(parts)


def scenario_field_tables():
    """One table per TOML table of an explicit scenario file."""
    parts = []
    for name, title in (("ScenarioBase", "Top level: every scenario"),
                        ("Scenario", "Top level: explicit scenarios"),
                        ("RobotSpec", "`[[robots]]` (one table per robot slot)"),
                        ("ObstacleSpec", "`[[obstacles]]` (one table per obstacle)"),
                        ("StructureSpec", "`[structure]`"),
                        ("TrajectorySpec", "`[structure.trajectory]`"),
                        ("FormationSpec", "`[structure.formation]` (and `formation` of a reshape)"),
                        ("Reshape", "`[[structure.reshapes]]`"),
                        ("LidarSpec", "`lidar = { ... }` (top level, optional)"),
                        ("PoseNoiseSpec", "`pose_noise = { ... }` (top level, optional)"),
                        ("ActuationNoiseSpec", "`actuation_noise = { ... }` (top level, optional)"),
                        ("RewardWeights", "`[reward]`")):
        parts.append(f"#### {title}\n\n" + field_table(name))
    return "\n".join(parts)


def random_table():
    """The parameters of `kind = "random"` (RandomScenario) that ScenarioBase does not have."""
    return field_table("RandomScenario")


def bundled_table():
    """Every bundled scenario: name, description and sizes, read from the scenario files."""
    from formation_env.scenarios import DATA, get_scenario

    rows = []
    for path in sorted(DATA.glob("*.toml")):
        sc = get_scenario(path.stem)
        n, m, k, f, _ = sc.dims()
        robots = getattr(sc, "robots", ())  # a `random` file's robots all start at t = 0 and stay
        joins = sum(r.joins_at > 0 for r in robots)
        leaves = sum(math.isfinite(r.leaves_at) for r in robots)
        rows.append([f"`{path.stem}`", sc.description, n, joins, leaves, m, f - 1, _value(sc.duration)])
    return _table(["name", "description", "robots", "join later", "leave", "obstacles", "reshapes", "duration (s)"], rows)


# (what is wrong, TOML text, "load" | "sample"): each rendered with the error it raises now.
ERROR_CASES = (
    ("unknown key", '[[robots]]\nx = 0.0\ny = 0.0\ncolour = "red"\n', "load"),
    ("wrong type", '[[robots]]\nx = "left"\ny = 0.0\n', "load"),
    ("missing required key", "[[robots]]\ny = 0.0\n", "load"),
    ("boolean written as a number", "[[robots]]\nx = 0.0\ny = 0.0\n\n[reward]\nper_second = 1\n", "load"),
    ("range with low > high", "[[robots]]\nx = [0.5, 0.1]\ny = 0.0\n", "load"),
    ("non-positive radius", "[[robots]]\nx = 0.0\ny = 0.0\n\n[[obstacles]]\nx = 1.0\ny = 0.0\nradius = -0.1\n", "load"),
    ("robot starts inside an obstacle", "[[robots]]\nx = 0.0\ny = 0.0\n\n[[obstacles]]\nx = 0.1\ny = 0.0\nradius = 0.05\n", "load"),
    ("priorities not distinct", "[[robots]]\nx = 0.0\ny = 0.0\npriority = 1\n\n[[robots]]\nx = 1.0\ny = 0.0\npriority = 1\n", "load"),
    ("unknown shape", '[[robots]]\nx = 0.0\ny = 0.0\n\n[structure]\nformation = { shape = "hexagon" }\n', "load"),
    ("nodes closer than two robot radii", '[[robots]]\nx = 0.0\ny = 0.0\n\n[structure]\nformation = { shape = "line", spacing = 0.1, num_nodes = 3 }\n', "load"),
    ("nodes faster than 0.8 v_max", '[[robots]]\nx = 0.0\ny = 0.0\n\n[structure]\ntrajectory = { kind = "line", speed = 0.2 }\n', "load"),
    ("waypoints without points", '[[robots]]\nx = 0.0\ny = 0.0\n\n[structure]\ntrajectory = { kind = "waypoints" }\n', "load"),
    ("sensing range not positive", "sensing_range = -1.0\n\n[[robots]]\nx = 0.0\ny = 0.0\n", "load"),
    ("lidar with no beams", "lidar = { beams = 0, range = 1.0 }\n\n[[robots]]\nx = 0.0\ny = 0.0\n", "load"),
    ("lidar field of view above 2 pi", "lidar = { beams = 8, range = 1.0, fov = 7.0 }\n\n[[robots]]\nx = 0.0\ny = 0.0\n", "load"),
    ("unknown lidar key", "lidar = { beams = 8, range = 1.0, rate = 10.0 }\n\n[[robots]]\nx = 0.0\ny = 0.0\n", "load"),
    ("negative noise", "pose_noise = { position = -0.01 }\n\n[[robots]]\nx = 0.0\ny = 0.0\n", "load"),
    ("observation delay not an integer", "observation_delay = 1.5\n\n[[robots]]\nx = 0.0\ny = 0.0\n", "load"),
    ("no free start point (raised by reset)", "[[robots]]\nx = [0.0, 0.05]\ny = 0.0\n\n[[obstacles]]\nx = 0.0\ny = 0.0\nradius = 0.2\n", "sample"),
)


def _error_of(text, mode):
    from formation_env.scenarios import ScenarioError, scenario_from_dict

    try:
        sc = scenario_from_dict(tomllib.loads(text), "my_scenario")
        if mode == "sample":
            sc.sample(np.random.default_rng(0))
    except ScenarioError as err:
        return str(err)
    raise AssertionError(f"error example no longer fails:\n{text}")


def errors_section():
    """Each ERROR_CASES file (as `my_scenario.toml`) and the ScenarioError it raises."""
    parts = []
    for title, text, mode in ERROR_CASES:
        parts.append(f"{title}:\n\n```toml\n{text}```\n\n> `{_error_of(text, mode)}`\n")
    return "\n".join(parts)


SECTIONS = {
    "observations": observation_table,
    "sensing": sensing_table,
    "state": state_table,
    "features": feature_table,
    "units": units_tables,
    "scenario_fields": scenario_field_tables,
    "random": random_table,
    "bundled": bundled_table,
    "errors": errors_section,
}


# --- rewriting the docs -------------------------------------------------------------------


def render_file(text):
    """`text` with every generated section replaced by what SECTIONS renders now."""
    def sub(match):
        name = match.group(2)
        if name not in SECTIONS:
            raise KeyError(f"unknown generated section {name!r}; known: {sorted(SECTIONS)}")
        return match.group(1) + SECTIONS[name]() + match.group(4)

    return _MARKER.sub(sub, text)


def sections_in(text):
    """Names of the generated sections in `text`, in order."""
    return [m.group(2) for m in _MARKER.finditer(text)]


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    check = "--check" in argv
    stale = []
    for path in sorted(DOCS.glob("*.md")):
        old = path.read_text()
        new = render_file(old)
        if new != old:
            stale.append(path.name)
            if not check:
                path.write_text(new)
    verb = "stale" if check else "rewritten"
    print(f"{verb}: {', '.join(stale)}" if stale else "docs up to date")
    return 1 if check and stale else 0


if __name__ == "__main__":
    raise SystemExit(main())
