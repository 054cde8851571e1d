"""formation-env: multi-robot formation navigation with dynamical virtual structures.

`parallel_env()` gives the PettingZoo ParallelEnv, `env()` its AEC view, `raw_env` the class,
`vector_env()` B worlds at once as arrays.
"""

from __future__ import annotations

from .envs import ENV_NAME, FormationParallelEnv, FormationVectorEnv, vector_env
from .envs.aec import aec_env
from .scenarios import Scenario, get_scenario, load_scenario, register_scenario, scenario_names

__version__ = "0.2.0"

raw_env = FormationParallelEnv


def parallel_env(scenario="paper_diamond", render_mode=None, max_cycles=None, action_bounds="clip", **overrides):
    """The PettingZoo ParallelEnv for `scenario` (name, TOML path or Scenario) with overrides."""
    return FormationParallelEnv(scenario, render_mode, max_cycles, action_bounds, **overrides)


def env(scenario="paper_diamond", render_mode=None, max_cycles=None, action_bounds="clip", **overrides):
    """The AEC view of `parallel_env` (`FormationAECEnv`: PettingZoo's parallel_to_aec that checks
    each action as it is given)."""
    return aec_env(parallel_env(scenario, render_mode, max_cycles, action_bounds, **overrides))


def __getattr__(name):
    # the policies load on first use: an env alone compiles none of their kernels
    if name in ("make_policy", "policy_names"):
        from . import policies

        return getattr(policies, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ENV_NAME", "FormationParallelEnv", "FormationVectorEnv", "Scenario", "env", "get_scenario", "load_scenario", "make_policy",
    "parallel_env", "policy_names",
    "raw_env", "register_scenario", "scenario_names", "vector_env", "__version__",
]
