"""Drawing (`PygameRenderer`), the viewer (`run_viewer`), videos (`record_episode`) and the
paper's figures (`paper_figures`); names load on first use, so importing `formation_env` needs
neither pygame nor a display (nor imageio or matplotlib)."""

_MODULES = {name: module for module, names in {  # exported name -> the module defining it
    "pygame_renderer": ("PygameRenderer", "ROBOT_COLOURS", "OBSTACLE_COLOUR", "robot_colour", "RENDER_MODES"),
    "viewer": ("run_viewer", "Viewer", "ViewerControls", "ViewerState", "Rollout", "world_overlay"),
    "recording": ("record_episode", "RecordEpisode", "VideoFile", "write_png"),
    "figures": ("paper_figures", "run_experiment"),
}.items() for name in names}
__all__ = list(_MODULES)


def __getattr__(name):
    if name in _MODULES:
        import importlib

        return getattr(importlib.import_module(f".{_MODULES[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
