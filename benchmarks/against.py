"""Two versions in one process: how much faster is the working tree's step than revision REV's?

`python -m benchmarks.against REV [--worlds B] [--robots N] [--obstacles M] [--rounds R]
[--numpy]` exports formation_env at git revision REV (as `benchmarks.equivalence` does), imports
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


def compare(old, new, b, n, m, rounds, warmup=20, seed=0):
    """Interleaved step windows of vector_env("random", b worlds, n robots, m obstacles) of the
    packages old and new: {"old_us", "new_us": median us per step, "ratio": median of the
    per-round old / new, "iqr": (q1, q3) of those ratios}."""
    envs = {}
    for key, package in (("old", old), ("new", new)):
        envs[key] = package.vector_env("random", num_worlds=b, seed=seed, num_robots=n, num_obstacles=m)
        envs[key].reset()
    actions = np.random.default_rng(seed).uniform(-1, 1, (400, b, envs["new"].num_slots, 2)).astype(np.float32)
    for env in envs.values():
        for i in range(warmup):
            env.step(actions[i])
    window = max(5, 2000 // b) if b < 1024 else 5  # >= 2000 world-steps: long against the timer at every B
    times = {"old": [], "new": []}
    at = warmup
    for r in range(rounds):
        for key in ("old", "new") if r % 2 else ("new", "old"):
            env, start = envs[key], time.perf_counter()
            for i in range(window):
                env.step(actions[(at + i) % len(actions)])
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
    args = parser.parse_args(argv)
    import formation_env as new

    with tempfile.TemporaryDirectory() as tmp:  # the old package's numba cache goes with it
        export(args.rev, tmp)
        old = load("formation_env_old", tmp)
        if Path(old.__file__).parent == Path(new.__file__).parent:
            raise SystemExit("both versions are the same files")
        r = compare(old, new, args.worlds, args.robots, args.obstacles, args.rounds)
    print(f"{args.rev} against the working tree, vector env {args.worlds}x{args.robots}x{args.obstacles}, "
          f"{args.rounds} rounds: old {r['old_us']:.1f} us, new {r['new_us']:.1f} us per step; "
          f"old/new {r['ratio']:.3f} (IQR {r['iqr'][0]:.3f}-{r['iqr'][1]:.3f})")


if __name__ == "__main__":
    main()
