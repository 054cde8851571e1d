"""Rendering of a `Simulation`: `PygameRenderer` and the colours it draws with; the interactive
viewer (`run_viewer`), episode videos (`record_episode`, `RecordEpisode`) and the paper's
figures (`paper_figures`).

Names are loaded on first use, so importing `formation_env` needs neither pygame nor a display
(nor imageio or matplotlib).
"""

_MODULES = {
    "PygameRenderer": "pygame_renderer", "ROBOT_COLOURS": "pygame_renderer", "OBSTACLE_COLOUR": "pygame_renderer",
    "robot_colour": "pygame_renderer", "RENDER_MODES": "pygame_renderer",
    "run_viewer": "viewer", "Viewer": "viewer", "ViewerControls": "viewer", "ViewerState": "viewer",
    "Rollout": "viewer", "world_overlay": "viewer",
    "record_episode": "recording", "RecordEpisode": "recording", "VideoFile": "recording",
    "paper_figures": "figures", "run_experiment": "figures",
}
_EXPORTS = tuple(_MODULES)


def __getattr__(name):
    if name in _MODULES:
        import importlib

        return getattr(importlib.import_module(f".{_MODULES[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_EXPORTS))


__all__ = list(_EXPORTS)
