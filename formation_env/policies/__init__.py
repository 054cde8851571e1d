"""Policies: reset(seed), act({agent: obs}) -> {agent: action}, act_batch((B, N, D)) -> (B, N, 2).

reference        the paper's controller (policies.reference), observations only, with our [X] rules
reference_paper  the same controller as the paper writes it (ReferenceParams.literal)
random           uniform actions, seeded by reset(seed)
potential_field  artificial potential fields, the classic baseline
go_to_target     the paper's attraction controller with obstacle avoidance switched off
sb3:<path>       a trained stable-baselines3 checkpoint (policies.sb3, needs the `rl` extra)
"""

from .base import BatchPolicy, Policy, unit_action
from .baselines import GoToTargetPolicy, RandomPolicy
from .potential_field import PotentialFieldPolicy
from .reference import ReferencePolicy
from .registry import make_policy, policy_names, register_policy

__all__ = ["BatchPolicy", "GoToTargetPolicy", "Policy", "PotentialFieldPolicy", "RandomPolicy", "ReferencePolicy", "make_policy",
           "policy_names", "register_policy", "unit_action"]
