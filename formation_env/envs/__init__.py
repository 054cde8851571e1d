"""Adapters over the engine: the PettingZoo parallel env (and its AEC view, module `aec`), the
vector env, its gymnasium.vector.VectorEnv view (module `gym_vector`), the SB3 VecEnv (module
`sb3_vec`, needs the `rl` extra) and the residual-action vector env."""

from .parallel import ENV_NAME, FormationParallelEnv
from .vector import FormationVectorEnv, vector_env

__all__ = ["ENV_NAME", "FormationParallelEnv", "FormationVectorEnv", "vector_env"]
