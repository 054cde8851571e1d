"""Same seeds, same actions, two versions: do they give the same episodes?

`python -m benchmarks.equivalence [--against REV]` exports formation_env at git revision REV
(default HEAD) into a temporary folder, runs the same rollouts with it and with the working
tree in two processes, and prints per case the largest observation and reward differences and
the first step where anything discrete (agents, terminations, nodes, contact events) differs.
A change meant to keep the episodes shows no discrete difference and float differences at the
level of rounding (docs/performance_log.md records what each round gave).
"""

from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tarfile
import tempfile
from io import BytesIO
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def rollouts(steps=900, vector_steps=300):
    """{case: trace} from the formation_env on sys.path (parallel and vector rollouts). 900
    parallel steps reach past the bundled scenarios' events (breakdown's leave and reshape at
    step 600, paper_diamond's join and reshape at step 800); the swarm worlds (`swarm.swarm_scenario`)
    are large enough for the neighbour grid to have many cells."""
    import formation_env

    out = {"_package": formation_env.__file__}
    cases = [(name, {}) for name in formation_env.scenario_names()]
    cases += [("random", {"trajectory": "any", "num_robots": 6, "num_obstacles": 8}),
              ("random", {"arena": (-1.3, 4.0, -1.5, 1.5), "num_obstacles": 6})]
    for name, kw in cases:
        env = formation_env.parallel_env(name, **kw)
        obs, _ = env.reset(seed=11)
        rng = np.random.default_rng(5)
        trace = []
        for _ in range(steps):
            if not env.agents:
                break
            acts = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
            obs, rew, term, trunc, info = env.step(acts)
            trace.append((obs, rew, term, {a: (i["node"], i["collisions"]) for a, i in info.items()},
                          env.sim.world.pose.copy()))
        out[f"parallel {name} {kw}"] = trace
    for b, n, m, arena in ((64, 5, 6, None), (256, 10, 10, (-1.6, 3.5, -1.2, 1.2))):
        venv = formation_env.vector_env("random", num_worlds=b, seed=9, num_robots=n, num_obstacles=m, arena=arena)
        venv.reset()
        rng = np.random.default_rng(2)
        trace = []
        for _ in range(vector_steps):
            o, r, _, _, info = venv.step(rng.uniform(-1, 1, (b, n, 2)))
            trace.append((o, r, info["collisions"], info["node"], venv.sim.world.pose.copy()))
        out[f"vector {b}x{n}x{m} arena={arena}"] = trace
    from .swarm import swarm_scenario  # worlds of many cells of the neighbour grid (issue 23)

    for n, m in ((100, 12), (300, 20)):
        venv = formation_env.vector_env(swarm_scenario(n, m), num_worlds=2, seed=9)
        venv.reset()
        rng = np.random.default_rng(3)
        trace = []
        for _ in range(vector_steps // 2):
            o, r, _, _, info = venv.step(rng.uniform(-1, 1, (2, n, 2)))
            trace.append((o, r, info["collisions"], info["node"], venv.sim.world.pose.copy()))
        out[f"vector swarm 2x{n}x{m}"] = trace
    return out


def compare(a, b):
    """Rows (case, steps, max |obs|, max |reward|, max |pose| (vector), first discrete diff)."""
    rows = []
    for case in a:
        if case.startswith("_"):
            continue
        x, y = a[case], b.get(case, [])
        first, d_obs, d_rew, d_pose = None, 0.0, 0.0, 0.0
        for k, (p, q) in enumerate(zip(x, y)):
            if case.startswith("parallel"):
                same = set(p[0]) == set(q[0]) and p[2] == q[2] and p[3] == q[3]
                if same:
                    d_obs = max([d_obs] + [float(np.abs(p[0][ag] - q[0][ag]).max()) for ag in p[0]])
                    d_rew = max([d_rew] + [abs(p[1][ag] - q[1][ag]) for ag in p[1]])
                    d_pose = max(d_pose, float(np.abs(p[4] - q[4]).max()))
            else:
                same = np.array_equal(p[2], q[2]) and np.array_equal(p[3], q[3])
                d_obs = max(d_obs, float(np.abs(p[0] - q[0]).max()))
                d_rew = max(d_rew, float(np.abs(p[1] - q[1]).max()))
                d_pose = max(d_pose, float(np.abs(p[4] - q[4]).max()))
            if not same:
                first = k
                break
        rows.append((case, min(len(x), len(y)), d_obs, d_rew, d_pose, first if len(x) == len(y) or first is not None else "length"))
    return rows


def export(rev, dest):
    """formation_env of git revision `rev` into dest (a folder), with the working tree's bundled
    scenario files in place of its own: they are data, so that only code differs (scenarios it
    does not have are left out: it may not read their fields)."""
    data = subprocess.run(["git", "archive", rev, "formation_env"], cwd=ROOT, check=True, capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(dest)
    for toml in (ROOT / "formation_env" / "scenarios" / "data").glob("*.toml"):
        target = Path(dest) / "formation_env" / "scenarios" / "data" / toml.name
        if target.exists():
            target.write_bytes(toml.read_bytes())


def _run(path, out):
    env = dict(os.environ, PYTHONPATH=str(path))
    # The version under test comes first on sys.path; this repository only supplies `benchmarks`.
    code = f"import pickle, sys; sys.path.append({str(ROOT)!r}); from benchmarks.equivalence import rollouts; " \
           f"pickle.dump(rollouts(), open({str(out)!r}, 'wb'))"
    return subprocess.Popen([sys.executable, "-c", code], cwd=path, env=env)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m benchmarks.equivalence", description=__doc__)
    parser.add_argument("--against", default="HEAD", help="git revision to compare the working tree with")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "old"
        old.mkdir()
        export(args.against, old)
        procs = [_run(old, Path(tmp) / "old.pkl"), _run(ROOT, Path(tmp) / "new.pkl")]
        if any(p.wait() for p in procs):
            raise SystemExit("a rollout failed")
        a = pickle.load(open(Path(tmp) / "old.pkl", "rb"))
        b = pickle.load(open(Path(tmp) / "new.pkl", "rb"))
    print(f"old: {a['_package']}\nnew: {b['_package']}")
    if a["_package"] == b["_package"]:
        raise SystemExit("both runs imported the same formation_env")
    print(f"{'case':60s} {'steps':>5s} {'max|obs|':>9s} {'max|rew|':>9s} {'max|pose|':>9s}  first discrete difference")
    for case, steps, d_obs, d_rew, d_pose, first in compare(a, b):
        print(f"{case[:60]:60s} {steps:5d} {d_obs:9.2e} {d_rew:9.2e} {d_pose:9.2e}  {'none' if first is None else first}")


if __name__ == "__main__":
    main()
