import csv
import os
import time

os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ["SDL_AUDIODRIVER"] = "dummy"

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("matplotlib", reason="figures need matplotlib (the plots extra)")

from PIL import Image  # noqa: E402

from formation_env.render import paper_figures  # noqa: E402
from formation_env.render.figures import EXPERIMENTS  # noqa: E402

N_ROBOTS = {"paper_diamond": 4, "paper_obstacles": 3}
N_NODES = {"paper_diamond": 4, "paper_obstacles": 3}
DURATION = {"paper_diamond": 90.0, "paper_obstacles": 60.0}


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    out = tmp_path_factory.mktemp("figures")
    start = time.perf_counter()
    paths = paper_figures(out, seed=0)
    return out, paths, time.perf_counter() - start


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def column(header, rows, name):
    k = header.index(name)
    return np.array([float(r[k]) if r[k] != "" else np.nan for r in rows])


def test_every_file_exists_and_pngs_are_images(figures):
    out, paths, seconds = figures
    assert seconds < 60.0
    names = {p.name for p in paths}
    for s in EXPERIMENTS:
        for panel in ("b_trajectories", "c_distance_error", "d_lyapunov"):
            assert f"{s}_{panel}.png" in names and f"{s}_{panel}.csv" in names
        assert f"{s}_b_obstacles.csv" in names and f"{s}_events.csv" in names
    assert all(p.exists() and p.stat().st_size > 0 and p.parent == out for p in paths)
    for p in paths:
        if p.suffix == ".png":
            with Image.open(p) as img:
                img.verify()
            with Image.open(p) as img:
                assert img.format == "PNG" and img.width > 300 and img.height > 150
                assert len(set(np.asarray(img.convert("L")).ravel().tolist())) > 10  # not blank
    assert not [p for p in out.iterdir() if ".tmp" in p.name]


@pytest.mark.parametrize("scenario", list(EXPERIMENTS))
def test_csv_columns_are_the_documented_ones(figures, scenario):
    out = figures[0]
    n, k = N_ROBOTS[scenario], N_NODES[scenario]
    robots = range(n)
    header, rows = read_csv(out / f"{scenario}_b_trajectories.csv")
    assert header == (["t", "target_x", "target_y", "target_theta"]
                      + [f"robot_{i}_{c}" for i in robots for c in ("x", "y", "theta")]
                      + [f"node_{j}_{c}" for j in range(k) for c in ("x", "y")])
    t = column(header, rows, "t")
    assert len(rows) == round(DURATION[scenario] / 0.05) + 1
    assert t[0] == 0.0 and t[-1] == pytest.approx(DURATION[scenario])
    header, rows = read_csv(out / f"{scenario}_c_distance_error.csv")
    assert header == ["t"] + [f"robot_{i}_error" for i in robots] + [f"robot_{i}_mode" for i in robots]
    modes = {r[header.index(f"robot_{i}_mode")] for r in rows for i in robots}
    assert modes <= {"attraction", "avoidance", "idle", ""}
    header, rows = read_csv(out / f"{scenario}_d_lyapunov.csv")
    assert header == ["t"] + [f"robot_{i}_lyapunov" for i in robots]
    v = np.array([column(header, rows, f"robot_{i}_lyapunov") for i in robots])
    assert np.nanmin(v) >= 0.0 and np.nanmax(v) <= np.pi**2 / 2 + 1e-9
    header, _ = read_csv(out / f"{scenario}_b_obstacles.csv")
    assert header == ["obstacle", "x", "y", "radius", "influence_radius"]
    header, _ = read_csv(out / f"{scenario}_events.csv")
    assert header == ["event", "robot", "t_start", "t_end", "body"]


def test_diamond_records_robot_4_joining_and_converging(figures):
    out = figures[0]
    header, rows = read_csv(out / "paper_diamond_events.csv")
    joins = [r for r in rows if r[0] == "join"]
    assert joins == [["join", "3", "40", "40", ""]]
    header, rows = read_csv(out / "paper_diamond_c_distance_error.csv")
    t, e4 = column(header, rows, "t"), column(header, rows, "robot_3_error")
    assert np.isnan(e4[t < 40.0 - 1e-9]).all() and np.isfinite(e4[t >= 40.0 - 1e-9]).all()
    final = [column(header, rows, f"robot_{i}_error")[-1] for i in range(4)]
    assert max(final) < 0.02


def test_obstacles_records_the_two_avoidances(figures):
    out = figures[0]
    header, rows = read_csv(out / "paper_obstacles_events.csv")
    bodies = {(r[1], r[4]) for r in rows if r[0] == "avoidance"}
    assert ("0", "obstacle 0") in bodies and ("2", "obstacle 1") in bodies
    header, rows = read_csv(out / "paper_obstacles_c_distance_error.csv")
    mode0 = [r[header.index("robot_0_mode")] for r in rows]
    assert "avoidance" in mode0 and mode0[-1] == "attraction"
    header, rows = read_csv(out / "paper_obstacles_b_obstacles.csv")
    assert [r[0] for r in rows] == ["0", "1"] and float(rows[0][4]) > float(rows[0][3])
