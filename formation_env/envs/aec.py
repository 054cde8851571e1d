"""The AEC view of the parallel env: PettingZoo's `parallel_to_aec`, checking each action as it
is given."""

from __future__ import annotations

from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper


class FormationAECEnv(parallel_to_aec_wrapper):
    """PettingZoo's AEC view of a `FormationParallelEnv`: agents act in turn and the world steps
    once every present agent has. `step` checks an action when it is given, so a bad one raises
    ValueError naming that agent and is not stored: the same agent acts again and the next valid
    action goes through (PettingZoo's own view would keep it and raise at every later step)."""

    def step(self, action):
        """Take the action (2,) of `agent_selection` (None for an agent that is done)."""
        agent = self.agent_selection
        if action is not None or not (self.terminations[agent] or self.truncations[agent]):
            action = self.env.check_action(agent, action)
        super().step(action)


def aec_env(parallel_env):
    """The AEC view of `parallel_env`, behind PettingZoo's order checks (as `parallel_to_aec`)."""
    return OrderEnforcingWrapper(FormationAECEnv(parallel_env))
