"""Rendering of a `Simulation`: `PygameRenderer` and the colours it draws with.

Names are loaded on first use, so importing `formation_env` needs neither pygame nor a display.
"""

_EXPORTS = ("PygameRenderer", "ROBOT_COLOURS", "OBSTACLE_COLOUR", "robot_colour", "RENDER_MODES")


def __getattr__(name):
    if name in _EXPORTS:
        from . import pygame_renderer

        return getattr(pygame_renderer, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_EXPORTS))


__all__ = list(_EXPORTS)
