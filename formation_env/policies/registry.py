"""Policies by name (listed in formation_env.policies): `make_policy("reference", env)`; add your
own with `register_policy`; "sb3:<path/to/model.zip>" loads a stable-baselines3 checkpoint."""

from __future__ import annotations

from .baselines import GoToTargetPolicy, RandomPolicy
from .potential_field import PotentialFieldPolicy
from .reference import ReferencePolicy

_REGISTRY = {}
SB3_PREFIX = "sb3:"


def register_policy(name, factory):
    """Register `factory(env, **kwargs) -> Policy` (a class or a function) under `name`."""
    if not callable(factory):
        raise TypeError(f"policy factory for {name!r} must be callable, got {factory!r}")
    if name.startswith(SB3_PREFIX):
        raise ValueError(f"policy names may not start with {SB3_PREFIX!r} (reserved for checkpoints), got {name!r}")
    _REGISTRY[name] = factory


def policy_names():
    """Registered policy names, sorted (plus any "sb3:<path>" checkpoint)."""
    return sorted(_REGISTRY)


def make_policy(name, env, **kwargs):
    """A new policy `name` for `env`, built with `kwargs` (e.g. ReferenceParams overrides)."""
    if name.startswith(SB3_PREFIX):
        from .sb3 import SB3Policy  # imports stable_baselines3 and torch: only when asked for

        return SB3Policy(env, name[len(SB3_PREFIX):], make_base=make_policy, **kwargs)
    if name not in _REGISTRY:
        raise ValueError(f"unknown policy {name!r}; registered: {policy_names()} or {SB3_PREFIX}<checkpoint path>")
    return _REGISTRY[name](env, **kwargs)


register_policy("reference", ReferencePolicy)
register_policy("reference_paper", ReferencePolicy.paper)
register_policy("random", RandomPolicy)
register_policy("potential_field", PotentialFieldPolicy)
register_policy("go_to_target", GoToTargetPolicy)
