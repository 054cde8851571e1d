"""Issue 23, the controller and the assignment at scale: `python -m benchmarks.swarm_controller
[--sizes 64 256 1024] [--steps 100] [--warmup 0] [--repeats 3] [--out PATH]`.

For each N one world of the bundled `swarm` scenario with N robots (and, as the small case, 1024
worlds of `random` with 4 robots) runs the reference controller in closed loop for `steps` steps
after a reset and `warmup` untimed steps (0: the transient of the robots converging; ~1000: a
settled formation); timed, as the median of `repeats` runs, in ms per step: the closed loop (env step
+ act_batch), act_batch alone on the recorded observations, and the engine's assignment stage
(`step.run` with ASSIGN alone, Algorithm 1) replayed on the recorded poses, nodes and previous
assignments. The engine's other stages are what the loop costs beyond the two.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

import formation_env
from formation_env.policies import make_policy
from formation_env.sim.step import ASSIGN, run

SIZES = (64, 256, 1024)


def _record(env, policy, steps, warmup=0):
    """Closed loop from a reset and `warmup` untimed steps: (ms per step, observations, (pose,
    nodes, previous) per step)."""
    obs, _ = env.reset(seed=0)
    policy.reset()
    for _ in range(warmup):
        obs, *_ = env.step(policy.act_batch(obs))
    sim, frames, states = env.sim, [], []
    took = 0.0
    for _ in range(steps):
        frames.append(obs)
        states.append((sim.world.pose.copy(), np.stack(sim._nodes), sim.assigned.copy()))
        t = time.perf_counter()
        obs, *_ = env.step(policy.act_batch(obs))
        took += time.perf_counter() - t
    return took / steps * 1e3, frames, states


def _assign_ms(sim, states):
    """ms per step of the ASSIGN stage alone on the recorded states (the world's pose is overwritten)."""
    episode, settings = sim._kernel_args()
    contacts = (sim.world.contact_flags, sim.world.contact_flags, sim.contacts)
    (b, n), took = sim.present.shape, 0.0
    empty = np.empty((b, n)), np.empty((b, n)), np.empty((0, n, 1), np.float32)
    for pose, nodes, previous in states:
        sim.world.pose[:] = pose
        out = (nodes, np.empty((b, n), np.int64), *empty)
        t = time.perf_counter()
        run(ASSIGN, sim._controls, previous, sim.observed, out, contacts, episode, sim.world.kernel_args(), settings, 0,
            b, sim._u)
        took += time.perf_counter() - t
    return took / len(states) * 1e3


def _act_ms(policy, frames):
    policy.reset()
    t = time.perf_counter()
    for o in frames:
        policy.act_batch(o)
    return (time.perf_counter() - t) / len(frames) * 1e3


def measure(scenario, num_worlds, steps, repeats, warmup=0, **overrides):
    """{"loop_ms", "act_batch_ms", "assign_ms", ...} per step (medians of `repeats` runs)."""
    env = formation_env.vector_env(scenario, num_worlds=num_worlds, seed=0, **overrides)
    policy = make_policy("reference", env)
    _record(env, policy, 2)  # compile
    runs = []
    for _ in range(repeats):
        loop, frames, states = _record(env, policy, steps, warmup)
        runs.append((loop, _act_ms(policy, frames), _assign_ms(env.sim, states)))
    loop, act, assign = (statistics.median(r[k] for r in runs) for k in range(3))
    n = env.sim.present.shape[1]
    return {"scenario": scenario, "B": num_worlds, "N": n, "steps": steps, "warmup": warmup, "loop_ms": loop, "act_batch_ms": act,
            "assign_ms": assign, "loop_steps_per_s": 1e3 / loop}


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m benchmarks.swarm_controller", description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES), help="robots in the swarm world")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--warmup", type=int, default=0, help="untimed closed-loop steps after each reset")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=None, help="also write the rows as JSON here")
    args = parser.parse_args(argv)
    rows = [measure("random", 1024, args.steps, args.repeats, args.warmup, num_robots=4)]
    rows += [measure("swarm", 1, args.steps, args.repeats, args.warmup, num_robots=n) for n in args.sizes]
    print("| scenario | B | N | warmup | closed loop (ms/step) | steps/s | act_batch (ms) | assignment stage (ms) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['scenario']} | {r['B']} | {r['N']} | {r['warmup']} | {r['loop_ms']:.2f} | {r['loop_steps_per_s']:.1f} | "
              f"{r['act_batch_ms']:.3f} | {r['assign_ms']:.3f} |")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
