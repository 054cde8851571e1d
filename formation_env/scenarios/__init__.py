"""Scenario registry: bundled TOML files plus the procedural `random` scenario."""

from __future__ import annotations

from pathlib import Path

from .loader import from_dict, load_scenario, scenario_from_dict
from .procedural import RandomScenario
from .spec import (SCORE_ALIGNED, ActuationNoiseSpec, FormationSpec, LidarSpec, ObstacleSpec, PoseNoiseSpec, Reshape,
                   RewardWeights, RobotSpec, Scenario, ScenarioBase, ScenarioError, StructureSpec, TrajectorySpec)

DATA = Path(__file__).parent / "data"
_REGISTRY: dict = {}


def register_scenario(name, factory):
    """Register `factory` (a scenario object, or a callable returning one) under `name`."""
    _REGISTRY[name] = factory


def scenario_names():
    """Every registered scenario name, bundled ones included, sorted."""
    return sorted(set(_REGISTRY) | {p.stem for p in DATA.glob("*.toml")} | {"random"})


def get_scenario(scenario="paper_diamond", **overrides):
    """A scenario (registered name, TOML path or object) with `overrides` replacing top-level fields."""
    if isinstance(scenario, ScenarioBase):
        base = scenario
    elif isinstance(scenario, (str, Path)) and str(scenario).endswith(".toml"):
        base = load_scenario(scenario)
    elif scenario in _REGISTRY:
        entry = _REGISTRY[scenario]
        base = entry() if callable(entry) else entry
    elif scenario == "random":
        base = RandomScenario()
    elif (DATA / f"{scenario}.toml").exists():
        base = load_scenario(DATA / f"{scenario}.toml")
    else:
        raise ScenarioError(f"unknown scenario {scenario!r}; bundled: {scenario_names()} (or pass a .toml path or a Scenario)")
    return base.with_overrides(**overrides) if overrides else base


__all__ = [
    "ActuationNoiseSpec", "FormationSpec", "LidarSpec", "PoseNoiseSpec", "ObstacleSpec", "RandomScenario", "Reshape", "RewardWeights", "RobotSpec", "SCORE_ALIGNED", "Scenario",
    "ScenarioBase", "ScenarioError", "StructureSpec", "TrajectorySpec", "from_dict", "get_scenario",
    "load_scenario", "register_scenario", "scenario_from_dict", "scenario_names",
]
