"""Artificial potential fields (Khatib 1986) mapped to unicycle commands: the classic method the
paper argues against, kept as a baseline. Acts on observations only, batched over (B, N)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sim.observations import NEIGHBOUR
from .base import BatchPolicy, unit_action


@dataclass(frozen=True)
class PotentialFieldParams:
    """k_att (1/s): attraction gain on the node offset; k_rep (m^3/s): repulsion gain;
    d0 (m): repulsion range from a body's surface; k_omega (1/s): heading gain."""

    k_att: float = 0.8
    k_rep: float = 0.002
    d0: float = 0.15
    k_omega: float = 3.0


class PotentialFieldPolicy(BatchPolicy):
    """Velocity command u = k_att (p_node - p) + v_node + sum of repulsions
    k_rep (1/d - 1/d0) / d^2 away from every observed obstacle and robot closer than d0
    (d: surface gap); the robot turns toward u (omega = k_omega * angle of u in its frame) and
    drives at |u| projected on its heading. Known weakness: local minima and oscillation in
    front of obstacles, which the limit-cycle controller avoids."""

    def __init__(self, env, params=None):
        super().__init__(env)
        self.params = params or PotentialFieldParams()
        sc = env.scenario
        self.v_max, self.omega_max, self.reverse = sc.v_max, sc.omega_max, sc.allow_reverse
        self.layout = env.observation_layout

    def act_batch(self, obs):
        """Unit actions (B, N, 2) for observations (B, N, obs_dim)."""
        p, lay = self.params, self.layout
        has = obs[..., lay.index("has_node")] > 0
        ux = p.k_att * obs[..., lay.index("node_x")] + obs[..., lay.index("node_vx")]
        uy = p.k_att * obs[..., lay.index("node_y")] + obs[..., lay.index("node_vy")]
        radius = obs[..., lay.index("radius")]
        for sl, count in ((lay.obstacle_slice, lay.obstacles), (lay.robot_slice, lay.robots)):
            blk = obs[..., sl].reshape(*obs.shape[:2], count, len(NEIGHBOUR))
            mask, bx, by, br = blk[..., 0] > 0, blk[..., 1], blk[..., 2], blk[..., 3]
            dist = np.hypot(bx, by)
            gap = np.maximum(dist - br - radius[..., None], 1e-3)
            push = np.where(mask & (gap < p.d0), p.k_rep * (1 / gap - 1 / p.d0) / gap**2, 0.0)
            ux -= (push * bx / np.maximum(dist, 1e-9)).sum(-1)
            uy -= (push * by / np.maximum(dist, 1e-9)).sum(-1)
        heading = np.arctan2(uy, ux)
        v = np.clip(np.hypot(ux, uy) * np.cos(heading), 0.0, self.v_max)
        omega = np.clip(p.k_omega * heading, -self.omega_max, self.omega_max)
        v, omega = np.where(has, v, 0.0), np.where(has, omega, 0.0)
        return unit_action(v, omega, self.v_max, self.omega_max, self.reverse)
