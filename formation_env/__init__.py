"""formation-env: multi-robot formation navigation with dynamical virtual structures.

`parallel_env()` gives the PettingZoo ParallelEnv, `env()` its AEC view, `raw_env` the class
(all three also as the versioned module `formation_v0`), `vector_env()` B worlds at once as
arrays and `GymnasiumVectorEnv` those worlds as a gymnasium.vector.VectorEnv.
"""

from __future__ import annotations

from . import formation_v0
from .envs import ENV_NAME, FormationParallelEnv, FormationVectorEnv, vector_env
from .formation_v0 import env, parallel_env, raw_env
from .scenarios import Scenario, get_scenario, load_scenario, register_scenario, scenario_names

__version__ = "0.2.0"


def __getattr__(name):
    # the policies load on first use: an env alone compiles none of their kernels
    if name in ("make_policy", "policy_names"):
        from . import policies

        return getattr(policies, name)
    if name == "GymnasiumVectorEnv":  # needs gymnasium >= 1.1, where the rest needs 1.0
        from .envs.gym_vector import GymnasiumVectorEnv

        return GymnasiumVectorEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ENV_NAME", "FormationParallelEnv", "FormationVectorEnv", "GymnasiumVectorEnv", "Scenario", "env", "formation_v0",
    "get_scenario", "load_scenario", "make_policy", "parallel_env", "policy_names",
    "raw_env", "register_scenario", "scenario_names", "vector_env", "__version__",
]
