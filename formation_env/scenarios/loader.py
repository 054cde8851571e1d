"""Scenario files: plain TOML read with tomllib, converted field by field with typed errors."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

from .procedural import RandomScenario
from .spec import (ActuationNoiseSpec, FormationSpec, LidarSpec, ObstacleSpec, PoseNoiseSpec, Reshape, RewardWeights,
                   RobotSpec, Scenario, ScenarioError, StructureSpec, TrajectorySpec)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

_NESTED = {c.__name__: c for c in (ActuationNoiseSpec, FormationSpec, LidarSpec, ObstacleSpec, PoseNoiseSpec, Reshape,
                                   RewardWeights, RobotSpec, StructureSpec, TrajectorySpec)}
_PLAIN = {"int": (int, "an integer"), "bool": (bool, "true or false"), "str": (str, "a string")}  # TOML type, words


def _convert(tp, value, path):
    """Check and convert a TOML value to the annotated type `tp` (a string annotation)."""
    tp = tp.strip()
    if tp.endswith("| None"):
        return None if value is None else _convert(tp[: -len("| None")], value, path)
    options = _split(tp, "|")
    if len(options) > 1:
        for option in options:
            try:
                return _convert(option, value, path)
            except ScenarioError:
                continue
        raise ScenarioError(f"{path} must be {tp}, got {value!r}")
    if tp in _NESTED:
        if not isinstance(value, dict):
            raise ScenarioError(f"{path} must be a table of {tp} fields, got {value!r}")
        return from_dict(_NESTED[tp], value, path)
    if tp == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            if value == "inf":
                return math.inf
            raise ScenarioError(f"{path} must be a number, got {value!r}")
        return float(value)
    if tp in _PLAIN:
        kind, words = _PLAIN[tp]
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise ScenarioError(f"{path} must be {words}, got {value!r}")
        return value
    if tp.startswith("tuple["):
        inner = _split(tp[6:-1], ",")
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{path} must be a list, got {value!r}")
        if len(inner) == 2 and inner[1] == "...":
            return tuple(_convert(inner[0], v, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(inner):
            raise ScenarioError(f"{path} must have {len(inner)} entries, got {value!r}")
        return tuple(_convert(t, v, f"{path}[{i}]") for i, (t, v) in enumerate(zip(inner, value)))
    raise TypeError(f"no TOML conversion for annotation {tp!r} at {path}")  # a bug in spec.py


def _split(s, sep):
    """Split an annotation string at top-level `sep` (not inside brackets), parts stripped."""
    depth, parts, cur = 0, [], ""
    for ch in s:
        depth += (ch == "[") - (ch == "]")
        if ch == sep and depth == 0:
            parts.append(cur.strip())
            cur = ""
        else:
            cur += ch
    return parts + [cur.strip()]


def from_dict(cls, data, path="scenario"):
    """Build dataclass `cls` from a dict, naming the path of any missing, unknown or mistyped field."""
    known = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ScenarioError(f"{path}: unknown field(s) {unknown}; valid: {sorted(known)}")
    kwargs = {}
    for name, f in known.items():
        if name in data:
            kwargs[name] = _convert(f.type, data[name], f"{path}.{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ScenarioError(f"{path}.{name} is missing (required)")
    return cls(**kwargs)


def scenario_from_dict(data, path="scenario"):
    """A `Scenario` (or `RandomScenario` when data has kind = "random") from a TOML-like dict."""
    data = dict(data)
    kind = data.pop("kind", "explicit")
    if kind == "random":
        return from_dict(RandomScenario, data, path)
    if kind != "explicit":
        raise ScenarioError(f"{path}.kind must be 'explicit' or 'random', got {kind!r}")
    return from_dict(Scenario, data, path)


def load_scenario(path):
    """Read a scenario TOML file (see docs/scenarios.md)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{path}: not valid TOML: {err}") from None
    try:
        return scenario_from_dict(data)
    except ScenarioError as err:
        raise ScenarioError(f"{path}: {err}") from None

