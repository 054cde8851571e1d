"""Parameters of the reference controller (Benzerrouk, Adouane, Lequievre, Martinet, IROS 2010).

Source tags: [P] symbol or rule from the paper, [X] value or rule of ours (the paper gives no
numbers except v_T = 4.2 cm/s). Defaults follow paper_spec.md section 9.

| field                 | symbol    | default  | unit  | source | meaning                                              |
|-----------------------|-----------|----------|-------|--------|------------------------------------------------------|
| v_max                 | v_max     | 0.15     | m/s   | P / X  | top linear speed, eq. (20a)                          |
| sigma                 | sigma     | 0.15     | m     | P / X  | speed blending distance, eq. (20a)                   |
| k1                    | k1        | 2.0      | 1/s   | P / X  | heading gain, eq. (20b)                              |
| delta                 | Delta     | 0.04     | m     | P / X  | safety margin, R_I = R_O + R_R + Delta               |
| xi                    | xi        | 0.01     | m     | P / X  | limit-cycle offset, R_c = R_I -/+ xi (Alg. 2)        |
| mu                    | mu        | 1.0      | 1     | X      | radial gain of the normalized limit cycle            |
| approach_gain         | k_f       | 0.3      | 1/s   | X      | final approach: v >= v_T + k_f d_S (0 = eq. 20a only)|
| omega_max             | omega_max | 4.0      | rad/s | X      | turn-rate saturation                                 |
| v_wheel_max           | -         | 0.40     | m/s   | X      | wheel speed limit (Khepera III)                      |
| wheel_base            | L         | 0.0916   | m     | X      | wheel track (Khepera III)                            |
| dt                    | dt        | 0.05     | s     | X      | control period (finite differences)                  |
| normalized_cycle      | -         | True     | -     | X      | eqs. (17)/(18) in units of R_c (False: metres)       |
| speed_to_obstacle     | -         | True     | -     | P      | avoidance: d_S to the obstacle P_S = O, else target  |
| avoid_robots          | -         | True     | -     | P / X  | other robots are obstacles of radius R_Rj            |
| robot_range           | -         | 0.10     | m     | X      | robots count only within R_I + robot_range           |
| velocity_compensation | -         | True     | -     | X      | add the obstacle's velocity to the field             |
| robot_compensation    | -         | approach | -     | X      | robots: their approach only ("full": all, "none")    |
| shadow_target         | -         | True     | -     | X      | node inside an influence circle -> its rim           |
| switch_margin         | -         | 0.02     | m     | X      | the avoided body stays unless another is this closer |
| ignore_behind         | -         | True     | -     | X      | a robot behind us on our way never hinders us        |
| cluster_obstacles     | -         | True     | -     | X      | merge obstacles the robot cannot pass between        |
| pass_margin           | -         | 0.02     | m     | X      | least margin each side in a gap (< delta: narrowing) |
| cluster_passes        | -         | 2        | 1     | X      | merge passes (clusters of clusters)                  |
| chatter_switches      | -         | 4        | 1     | X      | more switches than this within ...                   |
| chatter_window        | -         | 5.0      | s     | X      | ... this window trigger a hold of ...                |
| chatter_hold          | -         | 2.0      | s     | X      | ... this long on the current obstacle                |
| turn_before_go        | -         | True     | -     | X      | v *= max(0, cos theta~) in avoidance                 |
| speed_barrier         | alpha     | 4.0      | 1/s   | X      | approach rate <= alpha * gap (robots: half); 0 = off |
| blocked_speed         | -         | 0.01     | m/s   | X      | a body holding v below this is the one avoided       |
| barrier_margin        | -         | 0.005    | m     | X      | gap the speed barrier keeps free                     |
| match_tolerance       | -         | 0.03     | m     | X      | identity match of the avoided body between steps     |
| node_jump             | -         | 0.01     | m     | X      | node moved more than predicted -> node switch        |

`ReferenceParams.literal()` is the paper as written (the `reference_paper` policy): every [X] rule
off, eqs. (17)-(18) in metres, other robots avoided as obstacles at any range (the paper requires it,
Sec. I). What it keeps because a simulation cannot run without it is listed in its docstring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from . import limit_cycle


@dataclass(frozen=True)
class ReferenceParams:
    """Gains, margins and switches of the reference controller; see the module table."""

    v_max: float = 0.15
    sigma: float = 0.15
    k1: float = 2.0
    delta: float = 0.04
    xi: float = 0.01
    mu: float = 1.0
    approach_gain: float = 0.3
    omega_max: float = 4.0
    v_wheel_max: float = 0.40
    wheel_base: float = 0.0916
    dt: float = 0.05
    normalized_cycle: bool = True
    speed_to_obstacle: bool = True
    avoid_robots: bool = True
    robot_range: float = 0.10
    velocity_compensation: bool = True
    robot_compensation: str = "approach"
    shadow_target: bool = True
    switch_margin: float = 0.02
    ignore_behind: bool = True
    cluster_obstacles: bool = True
    pass_margin: float = 0.02
    cluster_passes: int = 2
    chatter_switches: int = 4
    chatter_window: float = 5.0
    chatter_hold: float = 2.0
    turn_before_go: bool = True
    speed_barrier: float = 4.0
    barrier_margin: float = 0.005
    blocked_speed: float = 0.01
    match_tolerance: float = 0.03
    node_jump: float = 0.01

    def __post_init__(self):
        positive = ("v_max", "sigma", "k1", "omega_max", "v_wheel_max", "wheel_base", "dt")
        non_negative = ("delta", "xi", "mu", "approach_gain", "switch_margin", "pass_margin", "robot_range", "match_tolerance", "node_jump", "chatter_window",
                        "chatter_hold", "speed_barrier", "barrier_margin", "blocked_speed")
        for name in positive + non_negative:
            value = getattr(self, name)
            if not (value > 0 if name in positive else value >= 0):
                raise ValueError(f"ReferenceParams.{name} must be {'>' if name in positive else '>='} 0, got {value!r}")
        if self.robot_compensation not in ("approach", "full", "none"):
            raise ValueError(f"ReferenceParams.robot_compensation must be 'approach', 'full' or 'none', "
                             f"got {self.robot_compensation!r}")
        if not self.xi < self.pass_margin <= self.delta:
            # The attractive orbit R_I - xi must stay off the margin, narrowed ones included.
            raise ValueError(f"ReferenceParams needs xi < pass_margin <= delta, got xi={self.xi!r}, "
                             f"pass_margin={self.pass_margin!r}, delta={self.delta!r}")
        if not self.xi < self.delta:
            # The paper requires xi < Delta: the attractive orbit R_I - xi must stay off the obstacle margin.
            raise ValueError(f"ReferenceParams.xi must be < delta, got xi={self.xi!r}, delta={self.delta!r}")

    @classmethod
    def literal(cls, **overrides):
        """The paper as written (Benzerrouk et al. 2010), the `reference_paper` policy: eqs. (17)-(18)
        in metres, Algorithm 2's direction and phase chosen afresh every period, the closest
        hindering body (obstacles, and every other robot at any range), eq. (12) with eq. (20a)'s
        speed, eq. (20b). Every [X] rule is off: no clusters, shadow target, chatter guard,
        turn-before-go, speed barrier, velocity compensation or final-approach speed. Kept, because
        a simulation cannot run without them: the speed and wheel limits (saturation), angle
        wrapping, pure pursuit where eq. (12) has no solution, omega_S by finite difference
        (attraction) or along the field (avoidance), and dt."""
        paper = dict(normalized_cycle=False, robot_range=math.inf, velocity_compensation=False, shadow_target=False,
                     cluster_obstacles=False, chatter_switches=0, turn_before_go=False,
                     speed_barrier=0.0, blocked_speed=0.0, approach_gain=0.0, switch_margin=0.0, ignore_behind=False)
        paper["pass_margin"] = overrides.get("delta", cls.delta)  # no narrowing
        return cls(**{**paper, **overrides})


# Gains' fields, in the order `from_params` gives them, and their types.
_GAINS = [("dt", float), ("v_max", float), ("sigma", float), ("k1", float), ("delta", float), ("xi", float),
          ("mu", float), ("approach_gain", float), ("omega_max", float), ("v_wheel_max", float), ("wheel_base", float),
          ("normalized", bool), ("speed_to_obstacle", bool), ("avoid_robots", bool), ("robot_range", float),
          ("compensation", int), ("shadow", bool), ("switch_margin", float), ("ignore_behind", bool), ("clusters", bool), ("pass_margin", float),
          ("passes", int), ("chatter_guard", bool), ("window", float), ("hold", float), ("turn_before_go", bool),
          ("barrier", float), ("barrier_margin", float), ("blocked_speed", float), ("match_tolerance", float), ("node_jump", float)]


class Gains(NamedTuple("Gains", _GAINS)):
    """ReferenceParams as the plain numbers the compiled controller reads (`from_params`), with
    the switches resolved. Units as in the module table;
    compensation is limit_cycle.OFF, APPROACH, FULL or NONE."""

    __slots__ = ()

    @classmethod
    def from_params(cls, p):
        """Gains of a ReferenceParams p."""
        modes = {"approach": limit_cycle.APPROACH, "full": limit_cycle.FULL, "none": limit_cycle.NONE}
        mode = modes[p.robot_compensation] if p.velocity_compensation else limit_cycle.OFF
        return cls(float(p.dt), float(p.v_max), float(p.sigma), float(p.k1), float(p.delta), float(p.xi),
                   float(p.mu), float(p.approach_gain), float(p.omega_max), float(p.v_wheel_max), float(p.wheel_base),
                   bool(p.normalized_cycle), bool(p.speed_to_obstacle), bool(p.avoid_robots), float(p.robot_range),
                   int(mode), bool(p.shadow_target), float(p.switch_margin), bool(p.ignore_behind),
                   bool(p.cluster_obstacles), float(p.pass_margin), int(p.cluster_passes), p.chatter_switches > 0, float(p.chatter_window),
                   float(p.chatter_hold), bool(p.turn_before_go), float(p.speed_barrier), float(p.barrier_margin), float(p.blocked_speed),
                   float(p.match_tolerance), float(p.node_jump))
