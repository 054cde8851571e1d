"""Episode videos, ".mp4" (H.264 via imageio-ffmpeg) or ".gif" (Pillow), streamed to a file
beside the path frame by frame (memory does not grow with the episode) and moved into place at
the end (a reader never sees half a video). Writer libraries are imported on a video's opening.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import uuid
from pathlib import Path

import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper

from .viewer import make_rollout, policy_label

FORMATS = (".mp4", ".gif")
GIF_COLOURS = 256
# The renderer draws fewer than 256 distinct colours; median cut then gives every colour its own
# palette entry (exact frames), where the octree method shifts most pixels.


def _temp_beside(path):
    """A fresh temporary Path beside `path`, same suffix. Not created: mkstemp's would stay owner-only."""
    return path.with_name(f".{path.stem}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp{path.suffix}")


def _require(module, what):
    """Import `module`, or raise an ImportError that names the extra to install."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(f"{what} needs {module.split('.')[0]}: pip install 'formation-env[video]'") from exc


def write_png(frame, path):
    """Write an (H, W, 3) uint8 frame to `path` as PNG, atomically (a reader never sees half a file)."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_beside(path)
    pygame.image.save(pygame.surfarray.make_surface(np.ascontiguousarray(np.asarray(frame).swapaxes(0, 1))), str(tmp))
    os.replace(tmp, path)


def _mp4_writer(tmp, fps):
    """An imageio writer streaming (H, W, 3) uint8 frames to ffmpeg (libx264, yuv420p)."""
    imageio = importlib.import_module("imageio.v2")
    # yuv420p needs even sides; macro_block_size=2 pads odd ones by one pixel instead of
    # imageio's default of rescaling to multiples of 16 (which changes the frame size).
    return imageio.get_writer(str(tmp), format="FFMPEG", mode="I", fps=fps, codec="libx264",
                              pixelformat="yuv420p", macro_block_size=2, quality=7)


class _GifWriter:
    """Writes each frame to the file as it comes: palette-quantized (Pillow's GIF encoder), as
    the rectangle that changed since the frame before, left in place (disposal 1)."""

    def __init__(self, tmp, fps):
        self._image = importlib.import_module("PIL.Image")
        self._gif = importlib.import_module("PIL.GifImagePlugin")
        self._file = open(tmp, "wb")
        self._duration_ms = 1000.0 / fps
        self._previous = None

    def append_data(self, frame):
        box = (0, 0, frame.shape[1], frame.shape[0])  # left, top, right, bottom px
        if self._previous is not None:
            changed = (frame != self._previous).any(-1)
            rows, cols = np.flatnonzero(changed.any(1)), np.flatnonzero(changed.any(0))
            # an unchanged frame still gets its (1 px) image, so the frame count and timing hold
            box = (int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1) if rows.size else (0, 0, 1, 1)
        img = self._image.fromarray(frame[box[1]:box[3], box[0]:box[2]])
        img = img.quantize(colors=GIF_COLOURS, method=self._image.Quantize.MEDIANCUT)
        if self._previous is None:
            self._file.write(b"".join(self._gif.getheader(img, info={"loop": 0, "duration": self._duration_ms})[0]))
        self._file.write(b"".join(self._gif.getdata(img, offset=box[:2], duration=self._duration_ms, disposal=1,
                                                    include_color_table=True)))
        self._previous = frame.copy()  # the caller may reuse its array

    def close(self):
        self._file.write(b";")  # the GIF trailer
        self._file.close()


class VideoFile:
    """One video being written to `path` (suffix in FORMATS) at `fps` frames per second:
    `append` (H, W, 3) uint8 frames of one size, then `close()` (returns the Path, or None and no
    file without frames) or `abort()`."""

    def __init__(self, path, fps=20):
        self.path = Path(path)
        if self.path.suffix.lower() not in FORMATS:
            raise ValueError(f"video path must end in one of {FORMATS}, got {str(path)!r}")
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps!r}")
        mp4 = self.path.suffix.lower() == ".mp4"
        for module in ("imageio_ffmpeg", "imageio.v2") if mp4 else ("PIL.GifImagePlugin",):
            _require(module, f"writing {self.path.suffix.lower()}")  # now, not mid-episode
        self.fps = fps
        self.frames = 0
        self.size = None  # (width, height) px of the frames
        self._tmp = self._writer = None

    def append(self, frame):
        frame = np.ascontiguousarray(frame, dtype=np.uint8)
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"frames must be (H, W, 3) uint8 arrays, got shape {frame.shape}")
        size = (frame.shape[1], frame.shape[0])
        if self._writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._tmp = _temp_beside(self.path)
            try:
                self._writer = (_mp4_writer if self.path.suffix.lower() == ".mp4" else _GifWriter)(self._tmp, self.fps)
            except BaseException:
                self.abort()
                raise
            self.size = size
        elif size != self.size:
            raise ValueError(f"frame size {size} differs from the video's {self.size}")
        self._writer.append_data(frame)
        self.frames += 1

    def close(self):
        if self._writer is None:
            return None
        try:
            self._writer.close()
            os.replace(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        self._writer = self._tmp = None
        return self.path

    def abort(self):
        """Stop writing (ffmpeg too) and delete the temporary file."""
        writer, self._writer = self._writer, None
        if writer is not None:
            with contextlib.suppress(Exception):  # a writer that failed may fail again on close
                writer.close()
        if self._tmp is not None:
            self._tmp.unlink(missing_ok=True)
        self._tmp = None


class RecordEpisode(BaseParallelWrapper):
    """Records the episodes of a parallel env made with render_mode="rgb_array": a frame after
    `reset`, every `every`-th step and the last (1 + ceil(n / every) for n steps), written at the
    episode's end, the next `reset` or `close` to `episode_path(k)`. fps: playback frames/s
    (1 / (every * dt) is real time); policy_name: HUD line "policy: NAME" when not None.
    `paths`, `frames` and `sizes` ((width, height) px) describe the files written; `last_frame`
    is the latest frame drawn."""

    def __init__(self, env, path, fps=20, every=1, policy_name=None):
        super().__init__(env)
        if getattr(env, "render_mode", None) != "rgb_array":
            raise ValueError(f"RecordEpisode needs an env made with render_mode='rgb_array', "
                             f"got {getattr(env, 'render_mode', None)!r}")
        if int(every) != every or every < 1:
            raise ValueError(f"every must be an integer >= 1, got {every!r}")
        if Path(str(path).replace("{episode}", "0")).suffix.lower() not in FORMATS:
            raise ValueError(f"video path must end in one of {FORMATS}, got {str(path)!r}")
        self.path_template = str(path)
        self.fps = fps
        self.every = int(every)
        self.policy_name = policy_name
        self.paths, self.frames, self.sizes = [], [], []
        self.episode = -1
        self._video = self.last_frame = None
        self._steps = 0  # in the current episode

    def episode_path(self, k):
        """Episode k's file: path.format(episode=k) if `path` has "{episode}", else `path` for
        k = 0 and "<stem>-<k><suffix>" beside it after."""
        if "{episode}" in self.path_template:
            return Path(self.path_template.format(episode=k))
        p = Path(self.path_template)
        return p if k == 0 else p.with_name(f"{p.stem}-{k}{p.suffix}")

    def reset(self, seed=None, options=None):
        self._finish()
        out = self.env.reset(seed=seed, options=options)
        self.episode += 1
        self._video = VideoFile(self.episode_path(self.episode), self.fps)
        self._steps = 0
        self._capture()
        return out

    def step(self, actions):
        out = self.env.step(actions)
        self._steps += 1
        over = not self.env.agents
        if self._video is not None and (self._steps % self.every == 0 or over):
            self._capture()
        if over:
            self._finish()
        return out

    def close(self):
        """Write the video of an unfinished episode, then close the env."""
        try:
            self._finish()
        finally:
            self.env.close()

    def _capture(self):
        frame = self.env.render()
        # The env's renderer is made by its first render: name the policy then, and render the
        # same step again (only the HUD changes; trails and contact counts stay as they are).
        renderer = getattr(self.env.unwrapped, "_renderer", None)
        if self.policy_name is not None and getattr(renderer, "policy_name", self.policy_name) != self.policy_name:
            renderer.policy_name = self.policy_name
            frame = self.env.render()
        self._video.append(frame)
        self.last_frame = frame

    def _finish(self):
        if self._video is None:
            return
        video, self._video = self._video, None
        written = video.close()
        if written is not None:
            self.paths.append(written)
            self.frames.append(video.frames)
            self.sizes.append(video.size)


def record_episode(scenario, policy, seed, path, max_cycles=None, fps=20, every=1, frame_path=None):
    """Run one episode of `policy` (see `viewer.make_rollout`, named in the HUD) on `scenario`
    with `seed` and write its video to `path` (".mp4" or ".gif"); max_cycles: steps (None: the
    scenario's); fps: playback frames/s; every: frame stride in steps (see `RecordEpisode`);
    frame_path: also write the last frame there as PNG. Returns {"path", "frames", "steps",
    "t_end" (s simulated), "fps", "width", "height" (px), "format" ("mp4" | "gif"), "scenario",
    "policy", "seed", "final_error" ({agent: m}), "frame" (frame_path or None)}."""
    import formation_env

    env = RecordEpisode(formation_env.parallel_env(scenario, render_mode="rgb_array", max_cycles=max_cycles),
                        path, fps=fps, every=every)
    try:
        rollout = make_rollout(env, policy)
        env.policy_name = policy_label(policy, rollout.policy)  # before reset: its frame is the first
        rollout.reset(seed)
        while not rollout.done:
            rollout.step()
        final_error = {a: float(info["distance_error"]) for a, info in sorted(rollout.infos.items())}
    finally:
        env.close()
    if frame_path is not None:
        write_png(env.last_frame, frame_path)
    width, height = env.sizes[-1]
    return {"path": str(env.paths[-1]), "frames": env.frames[-1], "steps": rollout.steps,
            "t_end": rollout.steps * env.unwrapped.dt, "fps": fps, "width": width, "height": height,
            "format": Path(path).suffix.lower().lstrip("."), "scenario": env.unwrapped.scenario.name,
            "policy": env.policy_name, "seed": seed, "final_error": final_error,
            "frame": None if frame_path is None else str(frame_path)}
