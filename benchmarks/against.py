"""Two versions in one process: how much faster is the working tree's step than revision REV's?

`python -m benchmarks.against REV [--worlds B | --parallel] [--robots N] [--obstacles M] [--rounds R]` exports formation_env at git revision REV (as `benchmarks.equivalence` does), imports
it beside the working tree's under another name, and times windows of vector-env steps of the two
in turn, the order reversed every round, on the same random actions. The machine's drift, which
can move runs minutes apart more than a change does, then moves both alike. Prints the median
of the per-round ratios old / new (> 1: the working tree is faster) and their interquartile
range. The in-process figures of docs/performance_log.md were measured this way.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .equivalence import export


def load(name, folder):
    """The formation_env package in folder, imported as module `name` (its imports are relative)."""
    pkg = Path(folder) / "formation_env"
    spec = importlib.util.spec_from_file_location(name, pkg / "__init__.py", submodule_search_locations=[str(pkg)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _vector(package, b, n, m, seed):
    env = package.vector_env("random", num_worlds=b, seed=seed, num_robots=n, num_obstacles=m)
    env.reset()
    return env.step


def _parallel(package, b, n, m, seed):
    """A step(actions (1, N, 2)) of parallel_env("random") that starts a new episode when one ends."""
    env = package.parallel_env("random", num_robots=n, num_obstacles=m)
    env.reset(seed=seed)
    slots = {a: i for i, a in enumerate(env.possible_agents)}

    def step(actions):
        if not env.agents:
            env.reset(seed=seed)
        env.step({a: actions[0, slots[a]] for a in env.agents})
    return step


def compare(old, new, b, n, m, rounds, warmup=20, seed=0, parallel=False):
    """Interleaved step windows of vector_env("random", b worlds, n robots, m obstacles), or of
    parallel_env("random") (`parallel`, b = 1), of the packages old and new: {"old_us",
    "new_us": median us per step, "ratio": median of the per-round old / new, "iqr": (q1, q3)
    of those ratios}."""
    make = _parallel if parallel else _vector
    envs = {key: make(package, b, n, m, seed) for key, package in (("old", old), ("new", new))}
    actions = np.random.default_rng(seed).uniform(-1, 1, (400, b, n, 2)).astype(np.float32)
    for step in envs.values():
        for i in range(warmup):
            step(actions[i])
    window = max(5, 2000 // b) if b < 1024 else 5  # >= 2000 world-steps: long against the timer at every B
    times = {"old": [], "new": []}
    at = warmup
    for r in range(rounds):
        for key in ("old", "new") if r % 2 else ("new", "old"):
            step, start = envs[key], time.perf_counter()
            for i in range(window):
                step(actions[(at + i) % len(actions)])
            times[key].append((time.perf_counter() - start) / window)
        at += window
    ratios = [o / w for o, w in zip(times["old"], times["new"])]
    q1, q2, q3 = np.quantile(ratios, [0.25, 0.5, 0.75])
    return {"old_us": float(np.median(times["old"])) * 1e6, "new_us": float(np.median(times["new"])) * 1e6,
            "ratio": float(q2), "iqr": (float(q1), float(q3))}


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m benchmarks.against", description=__doc__)
    parser.add_argument("rev", help="git revision to time the working tree against")
    parser.add_argument("--worlds", type=int, default=32)
    parser.add_argument("--robots", type=int, default=4)
    parser.add_argument("--obstacles", type=int, default=4)
    parser.add_argument("--rounds", type=int, default=40)
    parser.add_argument("--parallel", action="store_true", help="parallel_env (one world) instead of the vector env")
    args = parser.parse_args(argv)
    import formation_env as new

    with tempfile.TemporaryDirectory() as tmp:  # the old package's numba cache goes with it
        export(args.rev, tmp)
        old = load("formation_env_old", tmp)
        if Path(old.__file__).parent == Path(new.__file__).parent:
            raise SystemExit("both versions are the same files")
        worlds = 1 if args.parallel else args.worlds
        r = compare(old, new, worlds, args.robots, args.obstacles, args.rounds, parallel=args.parallel)
    what = "parallel env " if args.parallel else f"vector env {worlds}x"
    print(f"{args.rev} against the working tree, {what}{args.robots}x{args.obstacles}, "
          f"{args.rounds} rounds: old {r['old_us']:.1f} us, new {r['new_us']:.1f} us per step; "
          f"old/new {r['ratio']:.3f} (IQR {r['iqr'][0]:.3f}-{r['iqr'][1]:.3f})")


if __name__ == "__main__":
    main()
