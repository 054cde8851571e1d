"""A MAPPO-style actor-critic for SB3's PPO: the critic reads the robot's observation and its
world's global state (`state()`), the actor the observation alone, so that the trained network
acts on what one robot observes (Yu et al., 2022, "The surprising effectiveness of PPO in
cooperative multi-agent games"). Parameters are shared by every robot, as in the plain IPPO set-up.

Each input row is [observation (local_dim), global state]; `FormationSB3VecEnv(central_critic=True)`
builds such rows. Needs the `rl` extra.
"""

from __future__ import annotations

from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import MlpExtractor
from stable_baselines3.common.utils import get_device
from torch import nn


class LocalActorExtractor(MlpExtractor):
    """SB3's MlpExtractor whose policy net reads only the first `local_dim` inputs."""

    def __init__(self, feature_dim, net_arch, activation_fn, local_dim, device="auto"):
        super().__init__(feature_dim, net_arch, activation_fn, device)
        sizes = net_arch.get("pi", []) if isinstance(net_arch, dict) else net_arch
        layers, last = [], int(local_dim)
        for size in sizes:
            layers += [nn.Linear(last, size), activation_fn()]
            last = size
        self.policy_net = nn.Sequential(*layers).to(get_device(device))
        self.local_dim = int(local_dim)

    def forward(self, features):
        """(actor latent, critic latent) of input rows (batch, feature_dim)."""
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features):
        """The actor's latent from the observation part of the rows only."""
        return self.policy_net(features[..., :self.local_dim])


class CentralCriticPolicy(ActorCriticPolicy):
    """ActorCriticPolicy with a `LocalActorExtractor`; `local_dim` (a policy_kwargs entry, kept in
    the saved model) is the length of the observation part of each row."""

    def __init__(self, *args, local_dim, **kwargs):
        self.local_dim = int(local_dim)
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self):
        self.mlp_extractor = LocalActorExtractor(self.features_dim, self.net_arch, self.activation_fn, self.local_dim,
                                                 self.device)

    def _get_constructor_parameters(self):
        return {**super()._get_constructor_parameters(), "local_dim": self.local_dim}
