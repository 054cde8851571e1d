"""`Layout`: one concrete episode start drawn from a scenario, as plain arrays (one world)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Layout:
    """Arrays for one world, padded to the scenario's sizes (N robots, M obstacles, K nodes,
    F formations, W waypoints). Units: m, rad, s.

    robot_pose (N, 3) start or join pose; robot_radius (N,); join_time, leave_time (N,) s;
    priority (N,) int (1 = highest); obstacle_pos, obstacle_vel (M, 2); obstacle_radius (M,);
    obstacle_mask (M,) bool; target (5,) = main target (x, y, theta, v, omega);
    waypoints (W, 2); formation_time (F,) s (inf = unused); formation_distance/angle/mask (F, K);
    arena (4,) = (x_min, x_max, y_min, y_max), +-inf when unbounded.
    """

    robot_pose: np.ndarray
    robot_radius: np.ndarray
    join_time: np.ndarray
    leave_time: np.ndarray
    priority: np.ndarray
    obstacle_pos: np.ndarray
    obstacle_vel: np.ndarray
    obstacle_radius: np.ndarray
    obstacle_mask: np.ndarray
    target: np.ndarray
    waypoints: np.ndarray
    is_waypoints: bool
    max_turn_rate: float
    formation_time: np.ndarray
    formation_distance: np.ndarray
    formation_angle: np.ndarray
    formation_mask: np.ndarray
    arena: np.ndarray

    @classmethod
    def empty(cls, n, m, k, f, w):
        """A blank layout with the given sizes (robots absent, obstacles masked out)."""
        return cls(
            robot_pose=np.zeros((n, 3)), robot_radius=np.full(n, 0.065), join_time=np.full(n, np.inf),
            leave_time=np.full(n, np.inf), priority=np.arange(1, n + 1),
            obstacle_pos=np.zeros((m, 2)), obstacle_vel=np.zeros((m, 2)), obstacle_radius=np.ones(m),
            obstacle_mask=np.zeros(m, bool),
            target=np.zeros(5), waypoints=np.zeros((w, 2)), is_waypoints=False, max_turn_rate=0.1,
            formation_time=np.full(f, np.inf), formation_distance=np.zeros((f, k)), formation_angle=np.zeros((f, k)),
            formation_mask=np.zeros((f, k), bool), arena=np.array([-np.inf, np.inf, -np.inf, np.inf]),
        )
