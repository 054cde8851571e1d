"""Top-down pygame view of one world of a `Simulation`. World frame: x right, y up, metres; screen:
pixels, origin top-left, y down. pygame is imported when a `PygameRenderer` is built, so the
colour constants need neither pygame nor a display."""

from __future__ import annotations

import importlib
import math
from collections import deque

import numpy as np

# RGB colours, 0-255. Robot slot i is drawn in robot_colour(i): tab10 without its red (contacts)
# and grey (obstacles), i.e. blue, orange, green, purple, brown, pink, olive, cyan, repeating.
ROBOT_COLOURS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189),
                 (140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207))
OBSTACLE_COLOUR = (70, 70, 70)
BACKGROUND_COLOUR = (255, 255, 255)
GRID_COLOUR = (232, 232, 232)
INFLUENCE_COLOUR = (150, 150, 170)
AVOIDED_COLOUR = (255, 140, 0)
CONTACT_COLOUR = (230, 0, 0)
STRUCTURE_COLOUR = (160, 160, 160)
WALL_COLOUR = TARGET_COLOUR = TEXT_COLOUR = (0, 0, 0)

GRID_SPACING = 0.5  # m
INFLUENCE_MARGIN = 0.04  # m: influence radius of an obstacle = R_O + R_R + this margin
CYCLE_DASH_PX = 8  # dash (and gap) length of a limit-cycle circle, pixels
ARROW_PX = 12  # length of the direction arrowhead on a limit cycle, pixels
ARROW_MAX_LEAD = math.pi / 2  # rad: the arrowhead sits at most this far ahead of its robot
PHASE_LABELS = {"attractive": "att", "repulsive": "rep"}
ARENA_FILL = 0.95  # camera="arena" leaves 5 % of the window free around the arena
_MAX_PX = 10**6  # pygame draws with C ints: far-off points are clamped, not overflowed
# A swarm's frame stays legible: without the main target's spokes to more than SPOKES_MAX nodes
# (they would cover the world) and without slot numbers when more than LABELS_MAX robots are in view.
SPOKES_MAX = 32
LABELS_MAX = 100
RENDER_MODES = ("human", "rgb_array")
CAMERAS = ("follow", "arena")


def robot_colour(slot):
    """RGB colour (0-255 ints) of robot slot `slot` (an int >= 0)."""
    return ROBOT_COLOURS[slot % len(ROBOT_COLOURS)]


def _lighter(colour, amount=0.6):
    """`colour` blended towards white by `amount` in [0, 1]."""
    return tuple(int(round(c + (255 - c) * amount)) for c in colour)


def cycle_arrow(centre, robot_xy, radius, direction, lead, length):
    """Arrowhead (tip, left, right), each (2,) world m, on the limit cycle of radius R_c m around
    `centre` (2,) m, `lead` rad ahead of the robot at `robot_xy` (2,) m, pointing the way it turns
    (direction +1 clockwise, -1 counter-clockwise, y up); length: m from tip to base."""
    c = np.asarray(centre, float)[:2]
    rel = np.asarray(robot_xy, float)[:2] - c
    a = math.atan2(rel[1], rel[0]) - direction * lead  # clockwise: the angle decreases
    tip = c + radius * np.array([math.cos(a), math.sin(a)])
    tangent = -direction * np.array([-math.sin(a), math.cos(a)])  # unit velocity of the orbit at the tip
    back = tip - length * tangent
    half = np.array([-tangent[1], tangent[0]]) * (length / 2)
    return tip, back + half, back - half


def _avoiding(overlay):
    """(slot or None, entry) of each "avoidance" entry; keys are slots or names ending in "_<slot>"."""
    for key, info in overlay.items():
        if not isinstance(info, dict) or info.get("mode") != "avoidance":
            continue
        if isinstance(key, (int, np.integer)):
            yield int(key), info
        else:
            tail = str(key).rsplit("_", 1)[-1]
            yield (int(tail) if tail.isdigit() else None), info


def _cycle_of(info):
    """(centre (2,) m, R_c m, direction +1 | -1 | 0) of an avoidance entry, None if unusable."""
    try:
        centre = np.asarray(info.get("body_xy"), float).reshape(-1)[:2]
        r_c = float(info.get("cycle_radius"))
    except (TypeError, ValueError):
        return None
    if centre.shape != (2,) or not np.all(np.isfinite(centre)) or not (math.isfinite(r_c) and r_c > 0):
        return None
    try:
        direction = int(np.sign(float(info.get("direction") or 0)))
    except (TypeError, ValueError):
        direction = 0
    return centre, r_c, direction


class PygameRenderer:
    """Draws one world of a `Simulation` (see `render`), as arrays ("rgb_array") or in a window
    ("human"); width, height: px; pixels_per_metre: scale of camera "follow" (on the main target),
    and of "arena" (fits a finite arena) when unbounded; fps: the window's; trail_length: positions
    kept per robot; policy_name: HUD line "policy: NAME" when not None. Trails and contact counts
    (per robot: a robot-robot contact counts twice) grow with each newly simulated step rendered
    and restart when time goes back, the world changes, or on `reset`."""

    metadata = {"render_modes": RENDER_MODES}

    def __init__(self, render_mode, width=800, height=600, pixels_per_metre=200.0, camera="follow",
                 fps=20, trail_length=400, policy_name=None):
        if render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES}, got {render_mode!r}")
        if camera not in CAMERAS:
            raise ValueError(f"camera must be one of {CAMERAS}, got {camera!r}")
        if width <= 0 or height <= 0 or pixels_per_metre <= 0 or fps <= 0 or trail_length < 0:
            raise ValueError("width, height, pixels_per_metre and fps must be > 0, trail_length >= 0; got "
                             f"{(width, height, pixels_per_metre, fps, trail_length)}")
        self._pg = importlib.import_module("pygame")
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        self.pixels_per_metre = float(pixels_per_metre)
        self.camera = camera
        self.fps = fps
        self.trail_length = int(trail_length)
        self.policy_name = policy_name
        # Camera of the latest frame: world point (m) at the window centre, and pixels per metre.
        self.centre = np.zeros(2)
        self.scale = self.pixels_per_metre
        self._window = self._clock = None
        self._font = False  # not tried yet; None where pygame.font cannot start
        self.reset()

    def reset(self):
        """Forget trails and collision counts (call at the start of an episode)."""
        self.trails = {}  # robot slot -> deque of (x, y) m, oldest first
        self.collisions = {"robot": 0, "obstacle": 0, "wall": 0}
        self._last = None  # (world index, simulated time s) of the latest frame

    def close(self):
        """Close the window, if one was opened."""
        if self._window is not None:
            self._pg.display.quit()
            self._window = self._clock = None

    def world_to_pixel(self, xy):
        """Pixel (px, py) ints of world point xy (m) under the latest frame's camera (at (0, 0) m before any)."""
        x, y = self._to_px(np.asarray(xy, float)[None, :2])[0]
        return int(x), int(y)

    def render(self, sim, world_index=0, overlay=None, policy_name=None):
        """Draw world `world_index` of `sim`; returns the frame, uint8 (height, width, 3), or None
        in "human" mode. overlay (see `viewer.world_overlay`, keys may be missing): an avoiding
        robot's obstacle is highlighted and its limit cycle (radius "cycle_radius" m around
        "body_xy" (2,) m) dashed in its colour, the arrowhead showing "direction" (filled when
        "phase" is attractive, hollow when repulsive). policy_name: for this frame only."""
        pg, w = self._pg, int(world_index)
        self._advance(sim, w)
        self._set_camera(sim, w)
        if self.render_mode == "human":
            if self._window is None:
                pg.display.init()
                self._window = pg.display.set_mode((self.width, self.height))
                pg.display.set_caption("formation_env")
                self._clock = pg.time.Clock()
            surface = self._window
            pg.event.pump()  # keeps the window responsive (and closable) between frames
        else:
            surface = pg.Surface((self.width, self.height))
        # Painter's order: references, obstacles over them, robots over everything, so a robot's
        # (and an obstacle's) centre pixel shows its own colour. Limit cycles lie outside the
        # bodies they circle (R_c > R_O): drawn after the obstacles, they hide no centre.
        surface.fill(BACKGROUND_COLOUR)
        self._draw_grid(surface)
        self._draw_arena(surface, sim.world.arena[w])
        self._draw_trails(surface)
        self._draw_structure(surface, sim, w)
        self._draw_obstacles(surface, sim, w, overlay or {})
        self._draw_cycles(surface, sim, w, overlay or {})
        self._draw_text(surface, sim, w, self.policy_name if policy_name is None else policy_name)
        self._draw_robots(surface, sim, w)
        if self.render_mode == "human":
            pg.display.flip()
            self._clock.tick(self.fps)
            return None
        return np.ascontiguousarray(pg.surfarray.array3d(surface).transpose(1, 0, 2), dtype=np.uint8)

    def _advance(self, sim, w):
        now = float(sim.time[w])
        if self._last is not None and (self._last[0] != w or now < self._last[1]):
            self.reset()
        if self._last is not None and now == self._last[1]:
            return
        if self._last is not None:  # contacts_* are the events of the latest step only
            for kind in self.collisions:
                self.collisions[kind] += int(np.sum(getattr(sim, f"contacts_{kind}")[w]))
        self._last = (w, now)
        if self.trail_length == 0:
            return
        for i in np.flatnonzero(sim.present[w]):
            trail = self.trails.setdefault(int(i), deque(maxlen=self.trail_length))
            trail.append(tuple(sim.world.pose[w, i, :2]))

    def _set_camera(self, sim, w):
        arena = sim.world.arena[w]
        if self.camera == "arena" and np.all(np.isfinite(arena)):
            x0, x1, y0, y1 = arena
            self.centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
            self.scale = ARENA_FILL * min(self.width / (x1 - x0), self.height / (y1 - y0))
        else:
            self.centre = np.asarray(sim.target[w, :2], float).copy()
            self.scale = self.pixels_per_metre

    def _to_px(self, xy):
        """World points (..., 2) m to pixel coordinates (..., 2) int under the current camera."""
        rel = (xy - self.centre) * self.scale
        px = np.stack([self.width / 2 + rel[..., 0], self.height / 2 - rel[..., 1]], axis=-1)
        return np.clip(np.round(px), -_MAX_PX, _MAX_PX).astype(int)

    def _in_view(self, px, margin):
        """(P,) bool: pixel points px (P, 2) within `margin` px of the window."""
        return ((px[:, 0] >= -margin) & (px[:, 0] < self.width + margin) & (px[:, 1] >= -margin)
                & (px[:, 1] < self.height + margin))

    def _robots_in_view(self, sim, w):
        """(slots (V,), centres [(x, y)] px, radii [r] px) of the present robots of world w whose
        disk reaches into the window."""
        slots = np.flatnonzero(sim.present[w])
        px = self._to_px(sim.world.pose[w, slots, :2])
        r = np.maximum(1, np.round(sim.world.radius[w, slots] * self.scale)).astype(int)
        seen = self._in_view(px, r)
        return slots[seen], [tuple(p) for p in px[seen].tolist()], r[seen].tolist()

    def _px_len(self, metres):
        return max(1, int(round(metres * self.scale)))

    def _get_font(self):
        """The HUD font, or None where pygame.font cannot start (text is then skipped)."""
        if self._font is False:
            try:
                self._pg.font.init()
                self._font = self._pg.font.Font(None, 18)
            except Exception:
                self._font = None
        return self._font

    def _visible_bounds(self):
        """(x_min, x_max, y_min, y_max) m of the world the window shows."""
        hw, hh = self.width / 2 / self.scale, self.height / 2 / self.scale
        cx, cy = self.centre
        return cx - hw, cx + hw, cy - hh, cy + hh

    def _draw_grid(self, surface):
        x0, x1, y0, y1 = self._visible_bounds()
        for x in np.arange(math.ceil(x0 / GRID_SPACING), math.floor(x1 / GRID_SPACING) + 1) * GRID_SPACING:
            px = self.world_to_pixel((x, 0.0))[0]
            self._pg.draw.line(surface, GRID_COLOUR, (px, 0), (px, self.height - 1))
        for y in np.arange(math.ceil(y0 / GRID_SPACING), math.floor(y1 / GRID_SPACING) + 1) * GRID_SPACING:
            py = self.world_to_pixel((0.0, y))[1]
            self._pg.draw.line(surface, GRID_COLOUR, (0, py), (self.width - 1, py))

    def _draw_arena(self, surface, arena):
        # Each finite side is a wall of its own, so half-bounded arenas draw correctly too.
        vx0, vx1, vy0, vy1 = self._visible_bounds()
        x0, x1, y0, y1 = arena
        lo_x, hi_x = max(x0, vx0 - 1), min(x1, vx1 + 1)
        lo_y, hi_y = max(y0, vy0 - 1), min(y1, vy1 + 1)
        walls = [((x, lo_y), (x, hi_y)) for x in (x0, x1) if np.isfinite(x)]
        walls += [((lo_x, y), (hi_x, y)) for y in (y0, y1) if np.isfinite(y)]
        for a, b in walls:
            self._pg.draw.line(surface, WALL_COLOUR, self.world_to_pixel(a), self.world_to_pixel(b), 3)

    def _draw_trails(self, surface):
        for i, trail in self.trails.items():
            if len(trail) >= 2:
                points = [tuple(p) for p in self._to_px(np.asarray(trail))]
                self._pg.draw.lines(surface, _lighter(robot_colour(i)), False, points, 1)

    def _draw_structure(self, surface, sim, w):
        pg = self._pg
        target = sim.target[w]
        t_px = self.world_to_pixel(target[:2])
        nodes = self._to_px(sim.node_pos[w])
        live = np.flatnonzero(sim.node_mask[w])
        for k in live if len(live) <= SPOKES_MAX else ():
            pg.draw.line(surface, STRUCTURE_COLOUR, t_px, tuple(nodes[k]), 1)
        led = np.flatnonzero(sim.present[w] & (sim.assigned[w] >= 0))
        for i, robot in zip(led, self._to_px(sim.world.pose[w, led, :2]).tolist()):
            pg.draw.line(surface, _lighter(robot_colour(i), 0.3), robot, tuple(nodes[sim.assigned[w, i]]), 1)
        for k in live[self._in_view(nodes[live], 5)]:
            pg.draw.circle(surface, STRUCTURE_COLOUR, tuple(nodes[k]), 5, 1)
        # Main target: a triangle (9 px) pointing along its heading, with a cross on its centre.
        c, s = math.cos(target[2]), -math.sin(target[2])  # screen y is down, so the heading's y flips
        corners = ((9, 0), (-0.6 * 9, 0.5 * 9), (-0.6 * 9, -0.5 * 9))  # along, across the heading
        triangle = [(t_px[0] + a * c - b * s, t_px[1] + a * s + b * c) for a, b in corners]
        pg.draw.polygon(surface, TARGET_COLOUR, triangle, 1)
        pg.draw.line(surface, TARGET_COLOUR, (t_px[0] - 3, t_px[1]), (t_px[0] + 3, t_px[1]))
        pg.draw.line(surface, TARGET_COLOUR, (t_px[0], t_px[1] - 3), (t_px[0], t_px[1] + 3))

    def _draw_obstacles(self, surface, sim, w, overlay):
        pg, wd, present = self._pg, sim.world, sim.present[w]
        # R_R of the largest robot, so the circle bounds every robot's influence zone.
        r_robot = float(wd.radius[w][present].max()) if present.any() else float(wd.radius[w].max(initial=0.0))
        influence = wd.obstacle_radius[w] + r_robot + INFLUENCE_MARGIN
        n_obstacles = len(wd.obstacle_mask[w])
        avoided = {(slot, int(info["obstacle"])) for slot, info in _avoiding(overlay) if slot is not None
                   and info.get("obstacle") is not None and 0 <= int(info["obstacle"]) < n_obstacles}
        centres = self._to_px(wd.obstacle_pos[w])
        live = np.flatnonzero(wd.obstacle_mask[w])
        for j in live:
            self._dashed_circle(surface, INFLUENCE_COLOUR, tuple(centres[j]), self._px_len(influence[j]))
        for slot, j in sorted(avoided):
            if wd.obstacle_mask[w, j]:
                pg.draw.circle(surface, AVOIDED_COLOUR, tuple(centres[j]), self._px_len(influence[j]), 2)
                if 0 <= slot < len(present) and present[slot]:
                    robot = self.world_to_pixel(wd.pose[w, slot, :2])
                    pg.draw.line(surface, AVOIDED_COLOUR, robot, tuple(centres[j]), 1)
        for j in live:
            pg.draw.circle(surface, OBSTACLE_COLOUR, tuple(centres[j]), self._px_len(wd.obstacle_radius[w, j]))

    def _draw_cycles(self, surface, sim, w, overlay):
        """The limit cycle of every avoiding robot (see `render`)."""
        pg, present = self._pg, sim.present[w]
        for slot, info in _avoiding(overlay):
            cycle = _cycle_of(info) if slot is not None and slot >= 0 else None
            if cycle is None:
                continue
            centre, r_c, direction = cycle
            colour = robot_colour(slot)
            c_px = self.world_to_pixel(centre)
            r_px = min(self._px_len(r_c), _MAX_PX)
            self._dashed_circle(surface, colour, c_px, r_px, dash_px=CYCLE_DASH_PX)
            if direction == 0:
                continue
            if slot < len(present) and present[slot]:
                # Just ahead of the robot, clear of its disk (drawn over everything afterwards).
                robot_xy = sim.world.pose[w, slot, :2]
                lead = min((self._px_len(sim.world.radius[w, slot]) + 2 * ARROW_PX) / r_px, ARROW_MAX_LEAD)
            else:  # no robot to place it by: the top of the circle
                robot_xy, lead = centre + np.array([0.0, r_c]), 0.0
            points = cycle_arrow(centre, robot_xy, r_c, direction, lead, ARROW_PX / self.scale)
            arrow = [tuple(p) for p in self._to_px(np.asarray(points))]
            phase = info.get("phase")
            # Filled while attracted to the cycle; hollow while repelled, with the background
            # inside so that the circle does not run through it.
            pg.draw.polygon(surface, colour if phase == "attractive" else BACKGROUND_COLOUR, arrow)
            if phase != "attractive":
                pg.draw.polygon(surface, colour, arrow, 1)
            self._draw_phase_label(surface, colour, c_px, arrow[0], PHASE_LABELS.get(phase))

    def _draw_phase_label(self, surface, colour, centre_px, tip_px, text):
        """`text` centred just outside the cycle, radially beyond the arrow's tip."""
        font = self._get_font()
        if font is None or text is None:
            return
        label = font.render(text, True, colour)
        out = np.subtract(tip_px, centre_px).astype(float)
        norm = float(np.hypot(*out))
        out = out / norm if norm > 0 else np.array([0.0, -1.0])
        offset = 0.5 * max(label.get_width(), label.get_height()) + 3
        x, y = np.asarray(tip_px, float) + offset * out
        surface.blit(label, (int(round(x - label.get_width() / 2)), int(round(y - label.get_height() / 2))))

    def _dashed_circle(self, surface, colour, centre, radius, dash_px=6):
        """A circle of `radius` px drawn as dashes about `dash_px` long with equal gaps."""
        # At most 4096 segments: circles far larger than the window get longer dashes instead.
        n = min(4096, max(8, int(2 * math.pi * radius / dash_px) // 2 * 2))
        a = np.linspace(0.0, 2 * math.pi, n + 1)
        pts = np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], -1)
        for k in range(0, n, 2):
            self._pg.draw.line(surface, colour, pts[k], pts[k + 1], 1)

    def _draw_text(self, surface, sim, w, policy_name):
        font = self._get_font()
        if font is None:
            return
        shown = self._robots_in_view(sim, w)
        for i, (x, y), r in zip(*shown) if len(shown[0]) <= LABELS_MAX else ():
            text = font.render(str(i), True, TEXT_COLOUR)
            # Up-right of the disk; the disks are drawn afterwards, so a label never hides one.
            surface.blit(text, (x + r + 1, y - r - text.get_height() + 2))
        has_node = sim.present[w] & (sim.assigned[w] >= 0)
        error = f"{100.0 * float(np.mean(sim.distance_error[w][has_node])):.1f} cm" if has_node.any() else "-"
        c = self.collisions
        lines = [f"t = {float(sim.time[w]):.2f} s", f"mean formation error = {error}",
                 f"contact events: robot {c['robot']}  obstacle {c['obstacle']}  wall {c['wall']}"]
        if policy_name is not None:
            lines.append(f"policy: {policy_name}")
        for row, line in enumerate(lines):
            # An opaque background keeps the text legible over walls and trails.
            surface.blit(font.render(line, True, TEXT_COLOUR, BACKGROUND_COLOUR), (6, 6 + 16 * row))

    def _draw_robots(self, surface, sim, w):
        pg, wd = self._pg, sim.world
        for i, centre, r in zip(*self._robots_in_view(sim, w)):
            th = wd.pose[w, i, 2]
            pg.draw.circle(surface, robot_colour(i), centre, r)
            # Heading line from half the radius to the rim: inside the disk, off its centre pixel.
            c, s = math.cos(th), -math.sin(th)
            pg.draw.line(surface, (255, 255, 255), (centre[0] + 0.5 * r * c, centre[1] + 0.5 * r * s),
                         (centre[0] + r * c, centre[1] + r * s), 2)
            if wd.touching[w][i]:
                pg.draw.circle(surface, CONTACT_COLOUR, centre, r, 2)
