"""The maths of Benzerrouk, Adouane, Lequievre, Martinet (IROS 2010), batched numpy.

attraction   line of sight, set-point eq. (12)            (dynamical target, Sec. III-A)
limit_cycle  influence circle, Algorithm 2, eqs. (17)-(19) (obstacle avoidance, Sec. III-B)
selection    hierarchical set-point selection (Fig. 2) and our conflict rules
law          control law eqs. (20)-(23), saturation
params       ReferenceParams: gains, margins, switches
"""

from .attraction import attraction_setpoint, line_of_sight, setpoint_angle, speed_ratio
from .law import clearance_speed, heading_error, linear_speed, lyapunov, saturate, setpoint_rate, turn_before_go, turn_rate
from .limit_cycle import (
    avoidance_direction,
    compensated_setpoint,
    cycle_field,
    cycle_jacobian,
    cycle_radius,
    cycle_setpoint,
    influence_radius,
    obstacle_frame,
)
from .params import ReferenceParams
from .selection import Bodies, Memory, Selection, cluster_obstacles, match_body, segment_hits_disk, select, shadow_target

__all__ = [
    "Bodies", "Memory", "ReferenceParams", "Selection", "attraction_setpoint", "avoidance_direction",
    "clearance_speed", "cluster_obstacles", "compensated_setpoint", "cycle_field", "cycle_jacobian", "cycle_radius", "cycle_setpoint",
    "heading_error", "influence_radius", "line_of_sight", "linear_speed", "lyapunov", "match_body",
    "obstacle_frame", "saturate", "segment_hits_disk", "select", "setpoint_angle", "setpoint_rate",
    "shadow_target", "speed_ratio", "turn_before_go", "turn_rate",
]
