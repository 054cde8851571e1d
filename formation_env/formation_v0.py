"""The environment as a versioned module, the way PettingZoo ships its own
(`from formation_env import formation_v0`; `formation_v0.env()`, `formation_v0.parallel_env()`,
`formation_v0.raw_env`), for code and tests that take such a module (pettingzoo.test's
`max_cycles_test`). `formation_env.env` and `formation_env.parallel_env` are these functions."""

from __future__ import annotations

from .envs.aec import aec_env
from .envs.parallel import FormationParallelEnv

raw_env = FormationParallelEnv


def parallel_env(scenario="paper_diamond", render_mode=None, max_cycles=None, action_bounds="clip", action_repeat=1,
                 **overrides):
    """The PettingZoo ParallelEnv for `scenario` (name, TOML path or Scenario) with overrides;
    each step applies its actions for `action_repeat` engine steps of dt (`FormationParallelEnv`)."""
    return FormationParallelEnv(scenario, render_mode, max_cycles, action_bounds, action_repeat, **overrides)


def env(scenario="paper_diamond", render_mode=None, max_cycles=None, action_bounds="clip", action_repeat=1, **overrides):
    """The AEC view of `parallel_env` (`FormationAECEnv`: PettingZoo's parallel_to_aec that checks
    each action as it is given)."""
    return aec_env(parallel_env(scenario, render_mode, max_cycles, action_bounds, action_repeat, **overrides))
