"""Network features: the observation re-expressed at fixed, documented scales, every entry in
[-1, 1], so that one network serves every scenario without running statistics.

Why not the raw observation under a running normalizer: fields that are constant in training
(a 4th neighbour slot of 4-robot worlds, masks, radii) get a variance near 0, and any change in
them at evaluation is multiplied ~1e4. Here every scale is a physical one: speeds over the
scenario's v_max, turn rates over omega_max, distances through tanh at fixed lengths.

Dropped from the observation: `progress` (relative to the episode length, so a 60 s episode looks
half as far along as a 30 s one) and `node_index` (an integer label whose value carries no
geometry). Neighbour slots are described by their surface gap through exp(-gap / scale): an empty
slot reads 0, "infinitely far", never "a body at your centre". The node offset is given at four
length scales, exp(-d / s) for s = 2, 10, 50, 200 cm (the score's own 2 and 10 cm among them), so
the last centimetres before the node stay resolved and a missing node reads "far" as well.
`FEATURES` is the table of docs/observations.md ("Network features").

Versions: 1 is the set above. 2 appends the node offset itself, signed, tanh(x / s) and
tanh(y / s) at s = 2 and 10 cm (`SIGNED_FEATURES`), continuous through the node where the
bearing flips from +1 to -1. (It was added to test whether that flip makes PPO hold a node by
alternating stop and go; it does not: docs/learning.md.) A checkpoint's config.json says its
version ([env] features = true, 1 or 2).
"""

from __future__ import annotations

import numpy as np

from ..sim.observations import HEAD, NEIGHBOUR

NODE_SCALES = (0.02, 0.1, 0.5, 2.0)  # m: exp(-d / s) of the node distance d
GAP_SCALES = (0.05, 0.3)  # m: exp(-gap / s) of a neighbour's surface gap
RADIUS_SCALE = 0.1  # m: tanh(r / s) of body radii (a Khepera III, 0.065 m, reads 0.57)

# (name, formula) of every feature, in order: the head, then per neighbour slot (obstacles first).
HEAD_FEATURES = (
    ("speed", "v / v_max"),
    ("turn_rate", "omega / omega_max"),
    ("radius", f"tanh(r / {RADIUS_SCALE} m)"),
    ("has_node", "1 if a node is assigned, else 0 (then every node feature is 0)"),
    ("node_bearing_cos", "x / d of the node offset (x, y) at distance d, robot frame (0 at d = 0)"),
    ("node_bearing_sin", "y / d"),
    *((f"node_near_{round(s * 100)}cm", f"exp(-d / {s} m), d: distance to the node") for s in NODE_SCALES),
    ("node_cos", "cos of node heading minus own heading"),
    ("node_sin", "sin of node heading minus own heading"),
    ("node_vx", "node velocity x / v_max, robot frame"),
    ("node_vy", "node velocity y / v_max"),
)
NEIGHBOUR_FEATURES = (
    ("mask", "1 if the slot holds a body, else 0 (then every feature of the slot is 0)"),
    ("bearing_cos", "x / d of the centre offset (x, y), robot frame"),
    ("bearing_sin", "y / d"),
    *((f"near_{round(s * 100)}cm", f"exp(-gap / {s} m), gap = d - both radii, floored at 0") for s in GAP_SCALES),
    ("radius", f"tanh(r / {RADIUS_SCALE} m)"),
    ("vx", "tanh(vx / v_max), robot frame"),
    ("vy", "tanh(vy / v_max)"),
)
# Version 2 only, after everything else (docs: "Versions" above).
SIGNED_FEATURES = tuple((f"node_{axis}_{round(s * 100)}cm", f"tanh({axis} / {s} m), {axis}: node offset, robot frame")
                        for s in NODE_SCALES[:2] for axis in "xy")
# After the slots, only where the layout has them (docs/sensing.md): each lidar beam, then the wall.
LIDAR_FEATURE = ("lidar", "reading / lidar.range, in [0, 1]")
WALL_FEATURES = (
    *((f"wall_near_{round(s * 100)}cm", f"exp(-d / {s} m), d: surface gap to the nearest wall") for s in GAP_SCALES),
    ("wall_cos", "direction to the nearest wall, robot frame"),
    ("wall_sin", "direction to the nearest wall, robot frame"),
)
_RAW = {name: k for k, (name, _, _) in enumerate(HEAD)}
_RAW_BLOCK = {name: k for k, (name, _, _) in enumerate(NEIGHBOUR)}


def feature_version(value):
    """The feature set of an [env] `features` value: 0 (raw observations; False), 1 (True) or 2."""
    if isinstance(value, bool) or value in (0, 1, 2):
        return int(value)
    raise ValueError(f"features must be true, false, 1 or 2 (the feature set), got {value!r}")


def feature_size(layout, version=1):
    """Length of one robot's feature vector for an `ObservationLayout` and feature set."""
    return len(feature_names(layout, version))


def feature_names(layout, version=1):
    """[(name, formula)] of every entry of the feature vector of set `version` (1 or 2)."""
    rows = list(HEAD_FEATURES)
    for kind, count in (("obstacle", layout.obstacles), ("robot", layout.robots)):
        rows += [(f"{kind}{k}_{name}", formula) for k in range(count) for name, formula in NEIGHBOUR_FEATURES]
    rows += [(f"{LIDAR_FEATURE[0]}{k}", LIDAR_FEATURE[1]) for k in range(layout.beams)] + list(WALL_FEATURES) * layout.walls
    return rows + list(SIGNED_FEATURES) * (feature_version(version) >= 2)


def _unit(x, y):
    """(x / d, y / d, d) with 0 / 0 read as (0, 0)."""
    d = np.hypot(x, y)
    safe = np.where(d > 0, d, 1.0)
    return np.where(d > 0, x / safe, 0.0), np.where(d > 0, y / safe, 0.0), d


def features(obs, layout, v_max, omega_max, version=1):
    """Features (..., feature_size(layout, version) + extra) float32 of observations (..., layout.size +
    extra) (any leading shape): the observation's entries in [-1, 1], then its `extra` trailing
    columns as they are (a residual env's base action, already unit). Lidar readings and the
    nearest wall, where the layout has them, come after the slots (`LIDAR_FEATURE`, `WALL_FEATURES`). v_max (m/s) and omega_max
    (rad/s) are the scenario's. An all-zero observation (an absent slot) gives all-zero features."""
    obs = np.asarray(obs, np.float64)
    if obs.shape[-1] < layout.size:
        raise ValueError(f"observations must hold the layout's {layout.size} entries, got shape {obs.shape}")
    extra, obs = obs[..., layout.size:], obs[..., :layout.size]
    h = lambda name: obs[..., _RAW[name]]  # noqa: E731
    has = h("has_node")
    cos_b, sin_b, d = _unit(h("node_x"), h("node_y"))
    head = [h("speed") / v_max, h("turn_rate") / omega_max, np.tanh(h("radius") / RADIUS_SCALE), has, cos_b, sin_b,
            *(has * np.exp(-d / s) for s in NODE_SCALES), h("node_cos"), h("node_sin"),
            np.clip(h("node_vx") / v_max, -1, 1), np.clip(h("node_vy") / v_max, -1, 1)]
    blocks = obs[..., layout.obstacle_slice.start:layout.robot_slice.stop].reshape(*obs.shape[:-1], layout.obstacles + layout.robots, len(NEIGHBOUR))
    b = lambda name: blocks[..., _RAW_BLOCK[name]]  # noqa: E731
    mask, radius = b("mask"), b("radius")
    cos_n, sin_n, dist = _unit(b("x"), b("y"))
    gap = np.maximum(dist - radius - h("radius")[..., None], 0.0)
    near = [mask * np.exp(-gap / s) for s in GAP_SCALES]
    per_slot = np.stack([mask, cos_n, sin_n, *near, np.tanh(radius / RADIUS_SCALE), np.tanh(b("vx") / v_max),
                         np.tanh(b("vy") / v_max)], -1)
    parts = [np.stack(head, -1), per_slot.reshape(*obs.shape[:-1], -1), _sensing(obs, layout)]
    if feature_version(version) >= 2:
        parts.append(np.stack([has * np.tanh(h(f"node_{axis}") / s) for s in NODE_SCALES[:2] for axis in "xy"], -1))
    out = np.concatenate([*parts, extra], -1)
    return out.astype(np.float32)


def _sensing(obs, layout):
    """The LIDAR_FEATURE and WALL_FEATURES columns (..., beams + 4 walls) of observations (...,
    layout.size)."""
    lidar = np.clip(obs[..., layout.lidar_slice] / layout.lidar_range, 0.0, 1.0)
    wall = obs[..., layout.wall_slice]
    if not layout.walls:
        return lidar
    here = obs[..., _RAW["radius"], None] > 0  # an absent slot's zeros must not read "at a wall"
    near = [here * np.exp(-wall[..., :1] / s) for s in GAP_SCALES]
    return np.concatenate([lidar, *near, wall[..., 1:]], -1)


def env_features(env, obs, version=1):
    """`features` (set `version`) of observations (..., obs_dim) of `env` (any env with
    `observation_layout` and `scenario`), at its scenario's v_max and omega_max."""
    return features(obs, env.observation_layout, env.scenario.v_max, env.scenario.omega_max, version)
