"""Two versions of the reference controller, the same observations: do they act the same?

`python -m benchmarks.reference_equivalence [--against REV]` exports formation_env at git
revision REV (default 9ea8df2, the last revision with the numpy and three-stage numba
controller) into a temporary folder. One version (`--record-with`, default the exported one,
whose engine does not change under you) records the observation sequences of closed-loop
reference rollouts: the paper scenarios paper_diamond and paper_obstacles and every entry of the
`standard` evaluation suite, `--worlds` worlds each, run past the end of the episode so that the
worlds restart, under the default params. Both versions then replay
every sequence in order (the controller has memory) through a ReferencePolicy of their own, in
separate processes; the policy sees only the observations (a stand-in env carries the scenario's
action scaling and layout), so only the controllers differ. The working tree's replay alternates
float32 and float64 observations. Per case it prints the largest difference of the unit actions,
in float64 (from the diagnostics v and omega: the float32 actions can differ by a rounding step
when v does by an ulp) and in float32, the largest setpoint and omega_s differences, and the steps
whose discrete diagnostics (mode, obstacle, direction, phase, and the flags) differ. Exits 1
when an action differs by more than --tol (1e-9) or anything discrete differs. Since 0.3.0 (#21:
the direction latch, the speed barrier's b, the final approach) the default controller acts
otherwise than 0.2.0's on purpose, so against older revisions this now reports those differences;
`--speed` still compares the two controllers' cost.

`--speed` also times act_batch on recorded closed-loop observations of 1024 worlds x 4 robots
(random scenario, 4 obstacles) in both versions, alternating processes, median of --rounds
rounds each, and the first-use compile time of each controller with its numba cache cleared
(first float32 call, then first float64 call).
"""

from __future__ import annotations

import argparse
import glob
import os
import pickle
import statistics
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
THIS = Path(__file__).resolve()
PARAMS = {"defaults": {}}  # paper_strict went with 0.3.0 (#21): ReferenceParams.literal() has no 0.2 twin
DISCRETE = ("mode", "obstacle", "direction", "phase", "obstacle_is_robot", "shadowed", "held", "unreachable")
SPEED_CASE = ("random", {"num_robots": 4, "num_obstacles": 4})


# --- inside a version's process (formation_env of that version first on sys.path) ----------------
def _stand_in_env(meta):
    """What ReferencePolicy reads from an env, without an engine: scenario scaling, layout, spaces."""
    import gymnasium

    try:
        from formation_env.sim.observations import ObservationLayout
    except ImportError:  # the flat layout of older revisions
        from formation_env.observations import ObservationLayout
    scenario = types.SimpleNamespace(dt=meta["dt"], v_max=meta["v_max"], omega_max=meta["omega_max"],
                                     allow_reverse=meta["allow_reverse"])
    return types.SimpleNamespace(
        scenario=scenario, observation_layout=ObservationLayout(meta["obstacles"], meta["robots"]),
        num_slots=meta["slots"], single_action_space=gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32),
        single_observation_space=gymnasium.spaces.Box(-np.inf, np.inf, (meta["dim"],), np.float32))


def record(jobs, dest):
    """Closed-loop reference rollouts, {key: (meta, obs (T, B, N, D) float32)} pickled to dest, for
    jobs [(key, scenario, overrides, params name, worlds, seed, steps)]; steps < 0 means the
    episode's length plus -steps (the worlds restart on their own at the end)."""
    import formation_env
    from formation_env.policies import ReferencePolicy

    out = {"_package": formation_env.__file__}
    for key, scenario, overrides, name, worlds, seed, steps in jobs:
        venv = formation_env.vector_env(scenario, num_worlds=worlds, seed=seed, **overrides)
        policy = ReferencePolicy(venv, **PARAMS[name])
        obs, _ = venv.reset()
        seen = []
        for _ in range(steps if steps >= 0 else venv.scenario.cycles - steps):
            seen.append(obs)
            obs, *_ = venv.step(policy.act_batch(obs))
        sc, lay = venv.scenario, venv.observation_layout
        meta = {"dt": float(sc.dt), "v_max": float(sc.v_max), "omega_max": float(sc.omega_max),
                "allow_reverse": bool(sc.allow_reverse), "obstacles": lay.obstacles, "robots": lay.robots,
                "slots": venv.num_slots, "dim": lay.size, "params": name}
        out[key] = (meta, np.stack(seen))
    with open(dest, "wb") as f:
        pickle.dump(out, f)


def replay(src, dest, alternate):
    """Actions and diagnostics of every recorded sequence replayed in order through a fresh
    ReferencePolicy (float64 observations on odd steps when `alternate`)."""
    import formation_env
    from formation_env.policies import ReferencePolicy

    with open(src, "rb") as f:
        recorded = pickle.load(f)
    out = {"_package": formation_env.__file__}
    for key, (meta, seq) in ((k, v) for k, v in recorded.items() if k != "_package"):
        policy = ReferencePolicy(_stand_in_env(meta), **PARAMS[meta["params"]])
        steps = []
        for t, obs in enumerate(seq):
            actions = policy.act_batch(obs.astype(np.float64) if alternate and t % 2 else obs)
            steps.append((actions, {k: np.array(v) for k, v in policy.diagnostics_batch.items()}))
        out[key] = (meta, steps)
    with open(dest, "wb") as f:
        pickle.dump(out, f)


def speed(src, rounds, dest):
    """act_batch rates (robot-steps/s) over `rounds` passes of the recorded sequence."""
    import formation_env
    from formation_env.policies import ReferencePolicy

    with open(src, "rb") as f:
        meta, seq = pickle.load(f)["speed"]
    policy = ReferencePolicy(_stand_in_env(meta))
    policy.act_batch(seq[0])  # compiled or loaded from the cache, untimed
    rates = []
    for _ in range(rounds):
        policy.reset()
        t0 = time.perf_counter()
        for obs in seq:
            policy.act_batch(obs)
        rates.append(seq.shape[0] * seq.shape[1] * seq.shape[2] / (time.perf_counter() - t0))
    with open(dest, "wb") as f:
        pickle.dump({"_package": formation_env.__file__, "rates": rates}, f)


def first_use(src, dest):
    """Seconds of the first act_batch on float32, then on float64 observations (import excluded)."""
    import formation_env
    from formation_env.policies import ReferencePolicy

    with open(src, "rb") as f:
        meta, seq = pickle.load(f)["speed"]
    times = []
    for obs in (seq[0, :2], seq[0, :2].astype(np.float64)):
        policy = ReferencePolicy(_stand_in_env(meta))
        t0 = time.perf_counter()
        policy.act_batch(obs)
        times.append(time.perf_counter() - t0)
    with open(dest, "wb") as f:
        pickle.dump({"_package": formation_env.__file__, "times": times}, f)


# --- in the calling process -------------------------------------------------------------------
def _child(version, *args):
    """Run this file's `args[0]` function in a process where `version` (a folder) supplies
    formation_env. The file runs as a script: importing the `benchmarks` package would import the
    working tree's formation_env first."""
    env = dict(os.environ, PYTHONPATH=str(version))
    return subprocess.Popen([sys.executable, str(THIS), "--child", *map(str, args)], cwd=version, env=env)


def _wait(*procs):
    if any(p.wait() for p in procs):
        raise SystemExit("a child process failed")


def _load(path):
    with open(path, "rb") as f:
        return pickle.load(f)


def _controller_caches(version):
    """The numba cache files of the reference controller in a version folder, either layout."""
    pkg = Path(version) / "formation_env"
    return (glob.glob(str(pkg / "policies" / "reference" / "__pycache__" / "*.nb[ic]"))
            + glob.glob(str(pkg / "kernels" / "__pycache__" / "reference.*.nb[ic]")))


def cases():
    """[(label, scenario, overrides)]: the paper scenarios, then the `standard` suite's entries
    (an entry that repeats a case under another label is named after both)."""
    from formation_env.evaluation import load_suite

    out = [("paper_diamond", "paper_diamond", {}), ("paper_obstacles", "paper_obstacles", {})]
    for entry in load_suite("standard")[1]:
        same = [k for k, (_, s, o) in enumerate(out) if (s, o) == (entry.scenario, entry.overrides)]
        if same:
            out[same[0]] = (f"{out[same[0]][0]} = {entry.label}", *out[same[0]][1:])
        else:
            out.append((entry.label, entry.scenario, dict(entry.overrides)))
    return out


def _unit(diag, meta):
    """Unit actions in float64 from the diagnostics v and omega (the env's scaling inverted)."""
    a0 = diag["v"] / meta["v_max"] if meta["allow_reverse"] else 2.0 * diag["v"] / meta["v_max"] - 1.0
    return np.clip(np.stack([a0, diag["omega"] / meta["omega_max"]], -1), -1.0, 1.0)


def compare(old, new):
    """Rows (case, params, steps, max |a64|, max |a32|, max |setpoint|, max |omega_s|, discrete
    differences: {key: steps}, first step with one)."""
    rows = []
    for key, (meta, a) in ((k, v) for k, v in old.items() if k != "_package"):
        b = new[key][1]
        d64 = d32 = d_set = d_ws = 0.0
        discrete, first = {}, None
        for t, ((act_a, diag_a), (act_b, diag_b)) in enumerate(zip(a, b)):
            d64 = max(d64, float(np.abs(_unit(diag_a, meta) - _unit(diag_b, meta)).max()))
            d32 = max(d32, float(np.abs(act_a.astype(np.float64) - act_b).max()))
            d_set = max(d_set, float(np.nanmax(np.abs(diag_a["setpoint"] - diag_b["setpoint"]), initial=0.0)))
            d_ws = max(d_ws, float(np.abs(diag_a["omega_s"] - diag_b["omega_s"]).max()))
            if list(diag_a) != list(diag_b) or any(diag_a[k].dtype != diag_b[k].dtype for k in diag_a):
                discrete["keys or dtypes"] = discrete.get("keys or dtypes", 0) + 1
                first = t if first is None else first
            for k in DISCRETE:
                if not np.array_equal(diag_a[k], diag_b[k]) or diag_a[k].dtype != diag_b[k].dtype:
                    discrete[k] = discrete.get(k, 0) + 1
                    first = t if first is None else first
            if np.isnan(diag_a["setpoint"]).tolist() != np.isnan(diag_b["setpoint"]).tolist():
                discrete["idle"] = discrete.get("idle", 0) + 1
                first = t if first is None else first
        rows.append((key[0], key[1], len(a), d64, d32, d_set, d_ws, discrete, first))
    return rows


def _speed(old, tmp, rounds):
    """Print act_batch rates (alternating processes) and first-use compile times of both versions."""
    src = tmp / "speed.pkl"
    rates = {"old": [], "new": []}
    for k in range(rounds):
        for name, version in (("old", old), ("new", ROOT)) if k % 2 == 0 else (("new", ROOT), ("old", old)):
            _wait(_child(version, "speed", src, 5, tmp / "rates.pkl"))
            rates[name] += _load(tmp / "rates.pkl")["rates"]
    print(f"\nact_batch, {SPEED_CASE[0]} {SPEED_CASE[1]}, 1024 worlds x 4 robots, M robot-steps/s "
          f"(median of {rounds} processes x 5 passes, alternating):")
    for name in rates:
        print(f"  {name}: median {statistics.median(rates[name]) / 1e6:.3f}  min {min(rates[name]) / 1e6:.3f}  "
              f"max {max(rates[name]) / 1e6:.3f}")
    print("first use with the controller's numba cache cleared (s): first float32 call, first float64 call")
    for name, version in (("old", old), ("new", ROOT)):
        for path in _controller_caches(version):
            os.unlink(path)
        _wait(_child(version, "first_use", src, tmp / "first.pkl"))
        print(f"  {name}: " + ", ".join(f"{t:.1f}" for t in _load(tmp / "first.pkl")["times"]))


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m benchmarks.reference_equivalence", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--against", default="9ea8df2", help="git revision to compare the working tree with")
    parser.add_argument("--record-with", choices=("old", "new"), default="old", help="version that records")
    parser.add_argument("--worlds", type=int, default=4, help="worlds per case")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--extra-steps", type=int, default=40, help="steps past the episode's end (restarts)")
    parser.add_argument("--tol", type=float, default=1e-9, help="largest action difference allowed")
    parser.add_argument("--speed", action="store_true", help="also time act_batch and first-use compilation")
    parser.add_argument("--rounds", type=int, default=6, help="timing processes per version with --speed")
    args = parser.parse_args(argv)
    from benchmarks.equivalence import export

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old = tmp / "old"
        old.mkdir()
        export(args.against, old)
        recorder = old if args.record_with == "old" else ROOT
        jobs = [((label, name), scenario, overrides, name, args.worlds, args.seed, -args.extra_steps)
                for label, scenario, overrides in cases() for name in PARAMS]
        t0 = time.perf_counter()
        _wait(_child(recorder, "record", repr(jobs), tmp / "obs.pkl"))
        print(f"recorded with {_load(tmp / 'obs.pkl')['_package']} in {time.perf_counter() - t0:.0f} s")
        _wait(_child(old, "replay", tmp / "obs.pkl", tmp / "old.pkl", 0),
              _child(ROOT, "replay", tmp / "obs.pkl", tmp / "new.pkl", 1))
        a, b = _load(tmp / "old.pkl"), _load(tmp / "new.pkl")
        print(f"old: {a['_package']}\nnew: {b['_package']} (float32 and float64 observations alternating)")
        if a["_package"] == b["_package"]:
            raise SystemExit("both runs imported the same formation_env")
        print(f"{'case':36s} {'params':12s} {'steps':>5s} {'max|a64|':>9s} {'max|a32|':>9s} {'max|th_S|':>9s} "
              f"{'max|w_S|':>9s}  discrete differences")
        failed = False
        for case, params, steps, d64, d32, d_set, d_ws, discrete, first in compare(a, b):
            what = "none" if not discrete else f"{discrete} (first at step {first})"
            print(f"{case[:36]:36s} {params:12s} {steps:5d} {d64:9.2e} {d32:9.2e} {d_set:9.2e} {d_ws:9.2e}  {what}")
            failed |= d64 > args.tol or bool(discrete)
        if args.speed:
            job = ("speed", *SPEED_CASE, "defaults", 1024, args.seed, 60)
            _wait(_child(recorder, "record", repr([job]), tmp / "speed.pkl"))
            _speed(old, tmp, args.rounds)
    print("FAIL" if failed else f"PASS: every action within {args.tol:g}, no discrete difference")
    return 1 if failed else 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        task, rest = sys.argv[2], sys.argv[3:]
        if task == "record":
            record(eval(rest[0]), rest[1])
        elif task == "replay":
            replay(rest[0], rest[1], rest[2] == "1")
        elif task == "speed":
            speed(rest[0], int(rest[1]), rest[2])
        elif task == "first_use":
            first_use(rest[0], rest[1])
    else:
        sys.exit(main())
