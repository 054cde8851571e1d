"""Swarm scale (issue 23): `python -m benchmarks.swarm [--quick] [--no-peers] [--timeline N] [--out PATH]`.

One world of N robots under random actions, N = 64, 256 and 1024, and B = 8 worlds of 1024:
env-steps/s of the vector env (one env-step steps every world once) beside navground's world of
the same N robots with its Dummy behaviour (C++, `World.run`), measured in the same run when
navground is installed (the `bench` extra), and the memory each world holds. The worlds come from
`swarm_scenario`: robots on a square grid, a polygon formation of as many nodes, static obstacles
ahead of them. Medians of `repeats` windows; see README.md (issue 23).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import statistics
import time

import numpy as np

import formation_env
from formation_env.scenarios import FormationSpec, ObstacleSpec, RobotSpec, Scenario, StructureSpec, TrajectorySpec

from . import memory_per_world

SWARM_N = (64, 256, 1024)
SWARM_WORLDS = ((8, 1024),)  # (B, N): several worlds of a swarm
SPACING = 0.3  # m between robot centres on the start grid (min separation 0.3 - 2 r)
OBSTACLE_RADIUS = 0.2  # m


def swarm_scenario(num_robots, num_obstacles=None):
    """Robots on a square grid behind x = -1 m, SPACING apart, a polygon formation of num_robots
    nodes moving along +x, and num_obstacles (default N / 16) static obstacles on a lattice ahead."""
    side = math.ceil(math.sqrt(num_robots))
    robots = [RobotSpec(x=-1.0 - SPACING * (i % side), y=SPACING * (i // side - (side - 1) / 2), heading=0.0)
              for i in range(num_robots)]
    m = num_robots // 16 if num_obstacles is None else num_obstacles
    across = math.ceil(math.sqrt(m))
    obstacles = [ObstacleSpec(x=1.0 + 1.2 * (k // across), y=1.2 * (k % across - (across - 1) / 2), radius=OBSTACLE_RADIUS)
                 for k in range(m)]
    formation = FormationSpec(shape="polygon", num_nodes=num_robots, spacing=0.25)
    structure = StructureSpec(trajectory=TrajectorySpec(kind="line", speed=0.042), formation=formation)
    return Scenario(name=f"swarm{num_robots}", robots=robots, obstacles=obstacles, structure=structure,
                    observed_robots=4, observed_obstacles=4)


def _median_rate(step, steps, repeats, warmup=5):
    """Median calls per second of step(k) over `repeats` windows of `steps` calls, after warmup."""
    for k in range(warmup):
        step(k)
    rates = []
    for r in range(repeats):
        t0 = time.perf_counter()
        for k in range(steps):
            step(warmup + r * steps + k)
        rates.append(steps / (time.perf_counter() - t0))
    return statistics.median(rates)


def random_walk(n, b=1):
    """(env, actions): the vector env of b worlds of `swarm_scenario(n)`, reset, and 32 steps of
    uniform random actions (32, b, n, 2), replayed in a loop by the swarm benchmarks."""
    env = formation_env.vector_env(swarm_scenario(n), num_worlds=b, seed=0)
    env.reset(seed=0)
    return env, np.random.default_rng(0).uniform(-1, 1, (32, b, n, 2)).astype(np.float32)


def bench_swarm(n, b=1, steps=20, repeats=5):
    """The vector env of b worlds of `swarm_scenario(n)` under random actions: env-steps/s."""
    env, acts = random_walk(n, b)
    rate = _median_rate(lambda k: env.step(acts[k % len(acts)]), steps, repeats)
    return {"N": n, "B": b, "env_steps_per_s": rate, "world_steps_per_s": rate * b}


def navground_world(n, num_obstacles=None):
    """navground's world of `swarm_scenario(n)`: the same robots (2WDiff, Dummy behaviour heading
    for a point 50 m ahead at the scenario's v_max) and obstacles, or None without navground."""
    try:
        from navground import sim
    except ImportError:
        return None
    sc = swarm_scenario(n, num_obstacles)
    agent = ("  - kinematics: {{type: 2WDiff, wheel_axis: 0.2, max_speed: {v}}}\n    behavior: {{type: Dummy}}\n"
             "    task: {{type: Waypoints, waypoints: [[{gx}, {y}]], tolerance: 0.1}}\n    position: [{x}, {y}]\n"
             "    orientation: 0\n    radius: {r}\n    control_period: {dt}\n")
    text = "agents:\n" + "".join(agent.format(v=sc.v_max, gx=r.x[0] + 50.0, x=r.x[0], y=r.y[0], r=r.radius, dt=sc.dt) for r in sc.robots)
    if sc.obstacles:
        text += "obstacles:\n" + "".join(f"  - position: [{o.x}, {o.y}]\n    radius: {o.radius}\n" for o in sc.obstacles)
    return sim.load_world(text), sc.dt


def bench_navground(n, steps=20, repeats=5):
    """navground's `navground_world(n)`: steps/s of World.run, or {"skipped": why}."""
    made = navground_world(n)
    if made is None:
        return {"N": n, "skipped": "navground not installed (pip install -e .[bench])"}
    world, dt = made
    with open(os.devnull, "w") as null, contextlib.redirect_stderr(null):
        rate = _median_rate(lambda k: world.run(1, dt), steps, repeats)
    return {"N": n, "steps_per_s": rate}


def swarm_table(quick=False, peers=True, log=print, sizes=None):
    """The rows of the swarm table: [{N, B, env_steps_per_s, world_steps_per_s, navground
    steps/s (one world rows), ratio, bytes_per_world}]; sizes: [(B, N)] (default: one world of
    each SWARM_N, then SWARM_WORLDS)."""
    steps, repeats = (5, 3) if quick else (20, 5)
    rows = []
    for b, n in sizes or [(1, n) for n in SWARM_N] + list(SWARM_WORLDS):
        few = max(2, steps * 64 // n) if n > 64 else steps * 4
        r = bench_swarm(n, b, few, repeats)
        if b == 1 and peers:
            ng = bench_navground(n, few * 4, repeats)
            r["navground_steps_per_s"] = ng.get("steps_per_s")
            r["ratio"] = r["env_steps_per_s"] / ng["steps_per_s"] if "steps_per_s" in ng else None
        r["bytes_per_world"] = memory_per_world(b, n, 0, swarm_scenario(n))["bytes_per_world"]
        rows.append(r)
        ng = f", navground {r['navground_steps_per_s']:.0f}/s, ratio {r['ratio']:.2f}" if r.get("ratio") else ""
        log(f"  swarm B={b} N={n}: {r['env_steps_per_s']:.1f} env-steps/s ({r['world_steps_per_s']:.1f} world-steps/s)"
            f"{ng}, {r['bytes_per_world'] / 1e6:.2f} MB/world")
    return rows


def timeline(n, steps=130, window=10, log=print):
    """One world of `swarm_scenario(n)` from a reset under the random actions of `random_walk`:
    per window of steps, the median env.step (us) and the mean number of robots in contact.
    The random walk brings the robots, 0.3 m apart, into contact after about 2 s, and each
    robot in contact costs the overlap resolution its queries."""
    env, acts = random_walk(n)
    for k in range(5):  # compiles
        env.step(acts[k])
    env.reset(seed=0)
    times, touching = [], []
    for k in range(steps):
        t0 = time.perf_counter()
        env.step(acts[k % len(acts)])
        times.append((time.perf_counter() - t0) * 1e6)
        touching.append(int(env.sim.world.touching.sum()))
    rows = []
    for k in range(0, steps, window):
        last = min(k + window, steps) - 1
        rows.append({"steps": [k, last], "median_us": statistics.median(times[k:last + 1]),
                     "robots_in_contact": statistics.mean(touching[k:last + 1])})
        log(f"  N={n} steps {k}-{last}: {rows[-1]['median_us']:.0f} us a step, "
            f"{rows[-1]['robots_in_contact']:.1f} robots in contact")
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m benchmarks.swarm", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    parser.add_argument("--no-peers", action="store_true", help="skip navground even when installed")
    parser.add_argument("--out", help="write the rows as JSON here")
    parser.add_argument("--timeline", type=int, metavar="N", help="instead: step cost and robots in contact over "
                        "130 steps from a reset, one world of N robots")
    args = parser.parse_args(argv)
    rows = timeline(args.timeline) if args.timeline else swarm_table(args.quick, not args.no_peers)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
