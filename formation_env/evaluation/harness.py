"""Evaluation harness: every (policy, suite entry, seed) episode scored with the same metrics.
DIR/episodes.csv (one row per episode) and DIR/summary.json (means, 95 % CIs) are written
atomically; DIR/episodes.jsonl gets each episode as it finishes, with the `engine_fingerprint` of
the code that ran it, so an interrupted run resumes and records of other code are run again.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .plots import CURVE_PERIOD, write_plots
from .metrics import EpisodeRecorder, episode_metrics, formation_error
from ..envs.parallel import FormationParallelEnv
from ..scenarios.loader import tomllib

SUITES = Path(__file__).parents[1] / "scenarios" / "suites"
KEY = ("policy", "scenario", "seed")
CSV_COLUMNS = [
    "policy", "scenario", "seed", "formation_error_mean", "formation_error_final",
    "formation_error_max_after_converge", "shape_error_mean", "shape_error_final", "converge_time",
    "reconfiguration_time", "reconfigurations", "collisions_robot", "collisions_obstacle", "collisions_wall",
    "collision_free", "min_clearance", "min_clearance_robot", "min_clearance_obstacle", "path_length",
    "mean_abs_omega", "smoothness", "avoidance_fraction", "duration", "success", "score",
]
SUMMARY_METRICS = [c for c in CSV_COLUMNS if c not in KEY]


@dataclass(frozen=True)
class SuiteEntry:
    """One scenario of a suite: `label` in the tables, `scenario` name/path, `overrides`."""

    label: str
    scenario: str
    overrides: dict = field(default_factory=dict)


def suite_names():
    """Names of the bundled suites."""
    return sorted(p.stem for p in SUITES.glob("*.toml"))


def load_suite(name):
    """(description, [SuiteEntry]) of a bundled suite name or a suite TOML path."""
    path = Path(name) if str(name).endswith(".toml") else SUITES / f"{name}.toml"
    if not path.exists():
        raise ValueError(f"unknown suite {name!r}; bundled: {suite_names()} (or a .toml path)")
    data = tomllib.loads(path.read_text())
    entries = [SuiteEntry(e["label"], e["scenario"], dict(e.get("overrides", {}))) for e in data["entries"]]
    return data.get("description", ""), entries


def run_episode(policy_name, entry, seed):
    """Run one episode of `entry` with policy `policy_name`; returns its metrics row."""
    from ..policies import make_policy  # loads the policies' kernels: only when a job runs

    env = FormationParallelEnv(entry.scenario, **entry.overrides)
    policy = make_policy(policy_name, env)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed=seed)
    rec = EpisodeRecorder(env)
    rec.record(_avoiding(policy, env))
    while env.agents:
        obs, *_ = env.step(policy.act(obs))
        rec.record(_avoiding(policy, env))
    env.close()
    trace = rec.trace()
    row = {"policy": policy_name, "scenario": entry.label, "seed": seed, **episode_metrics(trace)}
    # e(t) every CURVE_PERIOD s for the plots (kept in episodes.jsonl, not in the CSV)
    every = max(1, int(round(CURVE_PERIOD / env.dt)))
    row["error_curve"] = [float(v) for v in formation_error(trace)[::every]]
    return row


def _avoiding(policy, env):
    diag = getattr(policy, "diagnostics", None)
    if diag is None:
        return None
    return np.array([diag.get(a, {}).get("mode") == "avoidance" for a in env.possible_agents])


def _run_job(job):
    return run_episode(*job)


def engine_fingerprint():
    """12 hex digits of a hash of formation_env's code and data files (*.py, *.toml): episodes
    recorded under another fingerprint may differ, even by rounding, from what runs now."""
    root = Path(__file__).parents[1]
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".toml") and "__pycache__" not in p.parts):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:12]


def evaluate(policies, suite="paper", episodes=20, seed=0, out=None, workers=1, backend="local",
             progress=True, plots=False):
    """Score every policy on every entry of `suite` for seeds seed .. seed + episodes - 1; returns
    (rows, summary). With `out`, writes there (plots/ too with `plots`), resuming a run."""
    _, entries = load_suite(suite)
    jobs = [(p, e, seed + k) for p in policies for e in entries for k in range(episodes)]
    out = Path(out) if out is not None else None
    done = {}
    engine = engine_fingerprint()
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        done, stale = _load_partial(out / "episodes.jsonl", engine)
        if stale and progress:
            print(f"{out / 'episodes.jsonl'}: {stale} episodes recorded by other formation_env code "
                  f"(not engine {engine}) are run again", file=sys.stderr)
    todo = [j for j in jobs if (j[0], j[1].label, j[2]) not in done]
    bar = _Progress(len(jobs), len(jobs) - len(todo), enabled=progress)
    try:
        with open(out / "episodes.jsonl", "a") if out is not None else contextlib.nullcontext() as sink:
            if sink is not None and sink.tell() > 0 and not (out / "episodes.jsonl").read_bytes().endswith(b"\n"):
                sink.write("\n")  # end a line cut by an interruption, so the next row starts clean
            for row in _execute(todo, workers, backend):
                done[(row["policy"], row["scenario"], row["seed"])] = row
                if sink is not None:
                    sink.write(json.dumps({**_jsonable(row), "engine": engine}) + "\n")
                    sink.flush()
                bar.advance()
    finally:
        bar.close()
    rows = [done[(p, e.label, s)] for p, e, s in jobs]
    summary = summarize(rows)
    if out is not None:
        _atomic_write(out / "episodes.csv", rows_to_csv(rows))
        _atomic_write(out / "summary.json", json.dumps(_jsonable(summary), indent=2, sort_keys=True) + "\n")
        if plots:
            write_plots(rows, summary, out / "plots")
    return rows, summary


def _execute(jobs, workers, backend):
    """Yield result rows of `jobs` in any order."""
    if backend == "ray":
        yield from _execute_ray(jobs, workers)
    elif backend != "local":
        raise ValueError(f"backend must be 'local' or 'ray', got {backend!r}")
    elif workers <= 1 or len(jobs) <= 1:
        yield from map(_run_job, jobs)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for f in as_completed([pool.submit(_run_job, j) for j in jobs]):
                yield f.result()


def _execute_ray(jobs, workers):
    try:
        import ray
    except ImportError:
        raise RuntimeError("backend 'ray' needs ray: pip install 'ray>=2.40'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=max(workers, 1), include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(_run_job)
        pending = [remote.remote(j) for j in jobs]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
    finally:
        if started:
            ray.shutdown()


def summarize(rows):
    """{policy: {scenario | "all": {metric: {"mean", "ci95", "n"}}}} over episodes; booleans
    become rates; a metric that is empty in some episodes (never converged) averages the rest."""
    groups = {}
    for r in rows:
        groups.setdefault(r["policy"], {}).setdefault(r["scenario"], []).append(r)
    for by in groups.values():
        by["all"] = [r for rs in list(by.values()) for r in rs]
    return {p: {s: {m: mean_ci([r[m] for r in rs]) for m in SUMMARY_METRICS} for s, rs in by.items()}
            for p, by in groups.items()}


def mean_ci(values):
    """Mean and half-width of the 95 % Student-t confidence interval of the finite values."""
    x = np.array([float(v) for v in values if v is not None], float)
    x = x[np.isfinite(x)]
    if len(x) < 2:
        return {"mean": float(x[0]) if len(x) else None, "ci95": None, "n": len(x)}
    from scipy.stats import t

    half = float(t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))
    return {"mean": float(x.mean()), "ci95": half, "n": int(len(x))}


TABLE = [("score", "score", 1.0, "{:.1f}"), ("success", "success", 100.0, "{:.0f}%"),
         ("formation_error_final", "e_final cm", 100.0, "{:.2f}"), ("converge_time", "t_conv s", 1.0, "{:.1f}"),
         ("collisions_robot", "rr", 1.0, "{:.2f}"), ("collisions_obstacle", "ro", 1.0, "{:.2f}"),
         ("min_clearance", "clear cm", 100.0, "{:.1f}")]


def _cell(v, metric, scale, fmt):
    if v["mean"] is None:
        return "-"
    ci = "" if v["ci95"] is None or metric == "success" else " ±" + fmt.format(v["ci95"] * scale).rstrip("%")
    return fmt.format(v["mean"] * scale) + ci


def format_table(summary):
    """The comparison table (mean +- 95 % CI per metric) as text."""
    head = ["policy", "scenario"] + [h for _, h, _, _ in TABLE]
    lines = [[p, s] + [_cell(metrics[m], m, scale, fmt) for m, _, scale, fmt in TABLE]
             for p, by in summary.items() for s, metrics in by.items()]
    widths = [max(len(str(r[i])) for r in [head] + lines) for i in range(len(head))]
    fmt_row = lambda r: "  ".join(str(c).ljust(w) for c, w in zip(r, widths))  # noqa: E731
    return "\n".join([fmt_row(head), fmt_row(["-" * w for w in widths])] + [fmt_row(r) for r in lines])


def rows_to_csv(rows):
    """CSV text of the rows (SI units; empty cell for a missing value)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows({k: "" if r.get(k) is None or (isinstance(r.get(k), float) and math.isnan(r[k])) else r[k]
                 for k in CSV_COLUMNS} for r in rows)
    return buf.getvalue()


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return None if not math.isfinite(float(obj)) else float(obj)
    return obj


def _load_partial(path, engine):
    """Finished episodes {(policy, scenario, seed): row} that `engine` recorded in `path`, and the count of others."""
    rows, stale = {}, 0
    for line in path.read_text().splitlines() if path.exists() else []:
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut by an interruption
        if r.pop("engine", None) != engine:
            stale += 1
            continue
        r = {k: np.nan if v is None and k not in ("converge_time", "reconfiguration_time") else v
             for k, v in r.items()}
        rows[(r["policy"], r["scenario"], r["seed"])] = r
    return rows, stale


def _atomic_write(path, text):
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


class _Progress:
    """A one-line progress bar on stderr with an ETA."""

    def __init__(self, total, done=0, enabled=True):
        self.total, self.done, self.enabled = total, done, enabled and total > 0
        self.start, self.start_done = time.time(), done
        self._draw()

    def advance(self):
        self.done += 1
        self._draw()

    def _draw(self):
        if self.enabled:
            rate = (self.done - self.start_done) / max(time.time() - self.start, 1e-9)
            eta = (self.total - self.done) / rate if rate > 0 else float("nan")
            filled = int(30 * self.done / self.total)
            bar = "#" * filled + "." * (30 - filled)
            sys.stderr.write(f"\r[{bar}] {self.done}/{self.total} episodes  ETA {eta:5.0f} s")
            sys.stderr.flush()

    def close(self):
        if self.enabled:
            sys.stderr.write("\n")
