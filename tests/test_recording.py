import os
import subprocess
import sys
from pathlib import Path

os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ["SDL_AUDIODRIVER"] = "dummy"

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import formation_env  # noqa: E402
from formation_env.policies import make_policy  # noqa: E402
from formation_env.render import RecordEpisode, VideoFile, record_episode  # noqa: E402

imageio = pytest.importorskip("imageio.v2", reason="recording needs imageio: pip install imageio")


def have_ffmpeg():
    try:
        import imageio_ffmpeg

        imageio_ffmpeg.get_ffmpeg_exe()
        return True
    except Exception:
        return False


needs_ffmpeg = pytest.mark.skipif(not have_ffmpeg(), reason="mp4 needs imageio-ffmpeg (pip install imageio-ffmpeg), "
                                                            "which could not be imported or has no ffmpeg binary")
FORMATS = ["gif", pytest.param("mp4", marks=needs_ffmpeg)]


def read_frames(path):
    fmt = "FFMPEG" if str(path).endswith(".mp4") else None
    reader = imageio.get_reader(str(path), format=fmt)
    try:
        return [np.asarray(f) for f in reader]
    finally:
        reader.close()


def no_temp_files(directory):
    return [p.name for p in directory.iterdir() if ".tmp" in p.name] == []


@pytest.mark.parametrize("ext", FORMATS)
@pytest.mark.parametrize("steps, every, frames", [(12, 1, 13), (23, 5, 6), (20, 5, 5)])
def test_record_episode_frame_count_and_size(tmp_path, ext, steps, every, frames):
    path = tmp_path / f"episode.{ext}"
    s = record_episode("paper_obstacles", "reference", 0, path, max_cycles=steps, every=every)
    assert s["path"] == str(path) and s["steps"] == steps and s["frames"] == frames
    assert (s["width"], s["height"]) == (800, 600) and s["format"] == ext
    got = read_frames(path)
    assert len(got) == frames
    assert all(f.shape[:2] == (600, 800) for f in got)
    assert no_temp_files(tmp_path)


def test_gif_frames_match_the_renderer(tmp_path):
    env = RecordEpisode(formation_env.parallel_env("paper_obstacles", render_mode="rgb_array", max_cycles=3),
                        tmp_path / "e.gif")
    obs, _ = env.reset(seed=0)
    policy = make_policy("reference", env.unwrapped)
    expected = [env.unwrapped.render()]  # a re-render of an unchanged step draws the same frame
    while env.agents:
        obs, *_ = env.step(policy.act(obs))
        expected.append(env.unwrapped.render())
    env.close()
    got = read_frames(tmp_path / "e.gif")
    assert len(got) == len(expected) == 4
    for g, e in zip(got, expected):
        # 256-colour quantization: nearly every pixel is exact, none is far off.
        diff = np.abs(g[..., :3].astype(int) - e.astype(int)).max(-1)
        assert (diff == 0).mean() > 0.99 and diff.max() < 64


def test_wrapper_writes_one_file_per_episode(tmp_path):
    env = RecordEpisode(formation_env.parallel_env("paper_diamond", render_mode="rgb_array", max_cycles=4),
                        tmp_path / "run.gif", every=2)
    policy = make_policy("reference", env.unwrapped)
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        policy.reset(seed=seed)
        while env.agents:
            obs, *_ = env.step(policy.act(obs))
    assert env.paths == [tmp_path / "run.gif", tmp_path / "run-1.gif"] and env.frames == [3, 3]
    obs, _ = env.reset(seed=2)  # an unfinished episode is written on close
    policy.reset(seed=2)
    env.step(policy.act(obs))
    env.close()
    assert env.paths[-1] == tmp_path / "run-2.gif" and env.frames[-1] == 1  # every=2: only the reset frame
    assert len(read_frames(tmp_path / "run-2.gif")) == 1
    assert no_temp_files(tmp_path)


def test_episode_template_path(tmp_path):
    env = RecordEpisode(formation_env.parallel_env("paper_obstacles", render_mode="rgb_array", max_cycles=2),
                        tmp_path / "ep_{episode}.gif")
    for seed in (0, 1):
        env.reset(seed=seed)
        while env.agents:
            env.step({a: np.zeros(2, np.float32) for a in env.agents})
    env.close()
    assert [p.name for p in env.paths] == ["ep_0.gif", "ep_1.gif"]


def test_wrapper_rejects_bad_settings(tmp_path):
    with pytest.raises(ValueError, match="rgb_array"):
        RecordEpisode(formation_env.parallel_env("paper_obstacles"), tmp_path / "x.gif")
    env = formation_env.parallel_env("paper_obstacles", render_mode="rgb_array")
    with pytest.raises(ValueError, match="must end in"):
        RecordEpisode(env, tmp_path / "x.avi")
    with pytest.raises(ValueError, match="every"):
        RecordEpisode(env, tmp_path / "x.gif", every=0)


def test_video_file_is_atomic_and_checks_frames(tmp_path):
    path = tmp_path / "v.gif"
    video = VideoFile(path, fps=10)
    frame = np.zeros((40, 60, 3), np.uint8)
    video.append(frame)
    video.append(frame + 255)
    assert not path.exists()  # nothing visible before close
    with pytest.raises(ValueError, match="differs"):
        video.append(np.zeros((20, 60, 3), np.uint8))
    assert video.close() == path and len(read_frames(path)) == 2 and no_temp_files(tmp_path)
    assert VideoFile(tmp_path / "empty.gif").close() is None and not (tmp_path / "empty.gif").exists()
    aborted = VideoFile(tmp_path / "aborted.gif")
    aborted.append(frame)
    aborted.abort()
    assert not (tmp_path / "aborted.gif").exists() and no_temp_files(tmp_path)


def moving_frames(n, height=600, width=800):
    """n frames like the renderer's: a light background, a grid, a disk-sized square that moves."""
    base = np.full((height, width, 3), 245, np.uint8)
    base[::100], base[:, ::100] = 200, 200
    for k in range(n):
        frame = base.copy()
        x, y = 20 + (7 * k) % (width - 60), 30 + (3 * k) % (height - 60)
        frame[y:y + 26, x:x + 26] = (31, 119, 180)
        yield frame


def test_gif_frames_reach_the_file_as_they_come(tmp_path):
    """(ffmpeg buffers an mp4's packets as it likes: its memory is checked below.)"""
    video = VideoFile(tmp_path / "v.gif", fps=20)
    sizes = []
    for frame in moving_frames(120, 240, 320):
        video.append(frame)
        temp = [p for p in tmp_path.iterdir() if ".tmp" in p.name]
        sizes.append(temp[0].stat().st_size if temp else 0)
    assert 0 < sizes[40] < sizes[80] < sizes[-1]  # in a few kB at a time (the file's buffer)
    video.close()
    assert len(read_frames(tmp_path / "v.gif")) == 120


PEAK = """
import resource, sys
sys.path.insert(0, {tests!r})
from test_recording import moving_frames
from formation_env.render import VideoFile
video = VideoFile(sys.argv[1], fps=20)
for frame in moving_frames(int(sys.argv[2])):
    video.append(frame)
video.close()
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)  # KiB on Linux
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="ru_maxrss is in KiB on Linux")
@pytest.mark.parametrize("ext", FORMATS)
def test_recording_memory_does_not_grow_with_the_episode(tmp_path, ext):
    """Peak memory of a process writing 800 x 600 frames: 250 frames cost no more than 10 (holding
    the frames, as GIFs once did, costs >= 0.48 MB each: 115 MB more here)."""
    script = PEAK.format(tests=str(Path(__file__).parent))
    peaks = [int(subprocess.run([sys.executable, "-c", script, str(tmp_path / f"v{n}.{ext}"), str(n)], check=True,
                                capture_output=True, text=True).stdout) for n in (10, 250)]
    assert peaks[1] - peaks[0] < 25 * 1024, peaks
