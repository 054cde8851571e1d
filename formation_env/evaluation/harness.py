"""Evaluation harness: every (policy, suite entry, seed) episode scored with the same metrics.
DIR/episodes.csv (one row per episode) and DIR/summary.json (means, 95 % CIs) are written
atomically; DIR/episodes.jsonl gets each episode as it finishes, with the `engine_fingerprint` of
the code that ran it and the `inputs_fingerprint` of its checkpoint and scenario files, so an
interrupted run resumes and records of other code or other files are run again.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import importlib.util
import io
import json
import math
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .plots import CURVE_PERIOD, write_plots
from .metrics import EpisodeRecorder, episode_metrics, formation_error
from ..envs.decision import check_action_repeat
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


def suite_path(name):
    """The TOML file of a bundled suite name or a suite TOML path; a ValueError names an unknown one."""
    path = Path(name) if str(name).endswith(".toml") else SUITES / f"{name}.toml"
    if not path.is_file():
        raise ValueError(f"unknown suite {name!r}; bundled: {', '.join(suite_names())} (or a .toml path)")
    return path


def load_suite(name):
    """(description, [SuiteEntry]) of a bundled suite name or a suite TOML path. A suite with
    `[[conditions]]` (label, overrides) holds every entry under every condition, labelled
    "entry/condition", the condition's overrides over the entry's."""
    path = suite_path(name)
    try:
        data = tomllib.loads(path.read_text())
        entries = [SuiteEntry(e["label"], e["scenario"], dict(e.get("overrides", {}))) for e in data["entries"]]
        entries = [SuiteEntry(f"{e.label}/{c['label']}", e.scenario, {**e.overrides, **c.get("overrides", {})})
                   for c in data["conditions"] for e in entries] if "conditions" in data else entries
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"suite {path}: not valid TOML: {err}") from None
    except (KeyError, TypeError, AttributeError, ValueError) as err:
        raise ValueError(f"suite {path}: needs [[entries]] tables with label, scenario and overrides, and [[conditions]] ones (if any) with label and overrides ({err!r})") from None
    labels = [e.label for e in entries]
    if len(set(labels)) < len(labels):
        raise ValueError(f"suite {path}: entry labels must differ, got {labels}")
    return data.get("description", ""), entries


def check_suite(name):
    """The entries of suite `name`, each scenario built once: a ValueError names a bad suite or entry."""
    _, entries = load_suite(name)
    for e in entries:
        try:
            FormationParallelEnv(e.scenario, **e.overrides).close()
        except (ValueError, TypeError, OSError) as err:
            raise ValueError(f"suite {name}, entry {e.label!r}: {err}") from None
    return entries


def check_policies(names):
    """Raise a ValueError naming the first bad policy: given twice (each is scored once), unknown,
    a checkpoint that is not there, or a checkpoint without stable-baselines3 installed."""
    from ..policies import policy_names
    from ..policies.registry import SB3_PREFIX

    names = list(names)
    for k, name in enumerate(names):
        if name in names[:k]:
            raise ValueError(f"policy {name!r} is given twice (each policy is scored once)")
        if not name.startswith(SB3_PREFIX):
            if name not in policy_names():
                raise ValueError(f"unknown policy {name!r}; registered: {', '.join(policy_names())} or {SB3_PREFIX}PATH")
        elif not Path(name[len(SB3_PREFIX):]).is_file():
            raise ValueError(f"policy {name!r}: no checkpoint file at {name[len(SB3_PREFIX):]}")
        elif importlib.util.find_spec("stable_baselines3") is None:
            raise ValueError(f"policy {name!r} needs stable-baselines3: pip install 'formation-env[rl]'")


def decision_period(policy, action_repeat=1):
    """Engine steps per decision `policy` is scored with: a checkpoint trained with `[env]
    action_repeat = k` (its config.json) is scored as trained, at k, unless its config.json
    deploys it at another period (`"deploy": {"action_repeat": j}`: the same network deciding
    every j engine steps); any other policy at `action_repeat`. Asking another repeat than 1 or
    k (j) of such a checkpoint is an error."""
    from ..policies.registry import SB3_PREFIX

    sidecar = Path(policy[len(SB3_PREFIX):]).parent / "config.json" if policy.startswith(SB3_PREFIX) else None
    meta = json.loads(sidecar.read_text()) if sidecar is not None and sidecar.is_file() else {}
    trained = meta.get("deploy", {}).get("action_repeat", meta.get("config", {}).get("env", {}).get("action_repeat", 1))
    if trained == 1:
        return action_repeat
    if action_repeat not in (1, trained):
        raise ValueError(f"policy {policy!r} acts at action_repeat {trained} (its config.json): it is scored at that period, "
                         f"not at action_repeat {action_repeat}")
    return trained


def play_episode(policy_name, scenario, seed, **overrides):
    """Run one episode of `scenario` (name, path or Scenario, with `overrides`) with policy
    `policy_name`, env and policy `reset(seed)`; returns (env, its `EpisodeTrace`, {agent: summed
    reward})."""
    from ..policies import make_policy  # loads the policies' kernels: only when a job runs

    env = FormationParallelEnv(scenario, **overrides)
    policy = make_policy(policy_name, env)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed=seed)
    rec = EpisodeRecorder(env)
    rec.record(_avoiding(policy, env))
    # Metrics sample every engine step of dt, whatever the decision period: their meaning (SI
    # time) must not depend on how often the policy decides.
    env.on_engine_step = lambda: rec.record(_avoiding(policy, env))
    totals = dict.fromkeys(env.possible_agents, 0.0)
    while env.agents:
        obs, rewards, *_ = env.step(policy.act(obs))
        for agent, r in rewards.items():
            totals[agent] += float(r)
    env.close()
    return env, rec.trace(), totals


def run_episode(policy_name, entry, seed):
    """Run one episode of `entry` with policy `policy_name`; returns its metrics row."""
    env, trace, _ = play_episode(policy_name, entry.scenario, seed, **entry.overrides)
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


def inputs_fingerprint(policy, entry):
    """12 hex digits of a hash of what an episode depends on beside formation_env's code: the policy
    name and, for "sb3:PATH", the checkpoint's files (model.zip, vecnormalize.pkl and config.json
    beside it); the suite entry's scenario and overrides, and its TOML file when it is a path."""
    from ..policies.registry import SB3_PREFIX

    files = [Path(entry.scenario)] if str(entry.scenario).endswith(".toml") else []
    if policy.startswith(SB3_PREFIX):
        model = Path(policy[len(SB3_PREFIX):])
        files += [model, model.parent / "vecnormalize.pkl", model.parent / "config.json"]
    digest = hashlib.sha256(json.dumps([policy, str(entry.scenario), entry.overrides], sort_keys=True, default=str).encode())
    for path in files:
        digest.update(b"\0" + (path.read_bytes() if path.is_file() else b"(none)"))
    return digest.hexdigest()[:12]


def progress_bar(total, unit, enabled=True, **kwargs):
    """A tqdm bar on stderr counting `total` `unit`s; drawn only when `enabled` and stderr is a
    terminal, so logs and pipes get no bar."""
    return tqdm(total=total, unit=unit, disable=None if enabled else True, dynamic_ncols=True, **kwargs)


def evaluate(policies, suite="paper", episodes=20, seed=0, out=None, workers=1, backend="local",
             progress=True, plots=False, fresh=False, action_repeat=1):
    """Score every policy on every entry of `suite` for seeds seed .. seed + episodes - 1; returns
    (rows, summary). With `out`, writes there (plots/ too with `plots`), resuming a run unless `fresh`.
    `action_repeat` (int >= 1): every env the harness makes holds each decision for that many engine
    steps (`parallel_env(action_repeat=...)`), except for checkpoints trained with a period of their
    own (`decision_period`); the metrics still sample every engine step."""
    check_policies(policies)
    if int(episodes) != episodes or episodes < 1 or int(seed) != seed or seed < 0:
        raise ValueError(f"episodes must be an integer >= 1 and seed >= 0, got episodes={episodes!r}, seed={seed!r}")
    _, entries = load_suite(suite)
    check_action_repeat(action_repeat)
    # a repeat is in the overrides, so that the inputs fingerprint tells runs apart
    by_policy = {p: [e if n == 1 else replace(e, overrides={**e.overrides, "action_repeat": n}) for e in entries]
                 for p in policies for n in [decision_period(p, action_repeat)]}
    jobs = [(p, e, seed + k) for p in policies for e in by_policy[p] for k in range(episodes)]
    out = Path(out) if out is not None else None
    done, engine, inputs = {}, engine_fingerprint(), {}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        inputs = {(p, e.label): inputs_fingerprint(p, e) for p in policies for e in by_policy[p]}
        if not fresh:
            done, others = _load_partial(out / "episodes.jsonl", engine, inputs)
            stale = sum((p, e.label, k) in others for p, e, k in jobs)
            if stale and progress:
                print(f"{out / 'episodes.jsonl'}: {stale} episodes recorded by other formation_env code (not engine "
                      f"{engine}) or from other checkpoint or scenario files are run again", file=sys.stderr)
    todo = [j for j in jobs if (j[0], j[1].label, j[2]) not in done]
    with progress_bar(len(jobs), "episode", progress, initial=len(jobs) - len(todo)) as bar, \
            open(out / "episodes.jsonl", "w" if fresh else "a") if out is not None else contextlib.nullcontext() as sink:
        if sink is not None and sink.tell() > 0 and not (out / "episodes.jsonl").read_bytes().endswith(b"\n"):
            sink.write("\n")  # end a line cut by an interruption, so the next row starts clean
        for row in _execute(todo, workers, backend):
            done[(row["policy"], row["scenario"], row["seed"])] = row
            if sink is not None:
                record = {**_jsonable(row), "engine": engine, "inputs": inputs[(row["policy"], row["scenario"])]}
                sink.write(json.dumps(record) + "\n")
                sink.flush()
            bar.update()
    rows = [done[(p, e.label, s)] for p, e, s in jobs]
    summary = summarize(rows)
    if out is not None:
        atomic_write(out / "episodes.csv", rows_to_csv(rows))
        atomic_write(out / "summary.json", json.dumps(_jsonable(summary), indent=2, sort_keys=True) + "\n")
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


def _load_partial(path, engine, inputs):
    """Finished episodes {(policy, scenario, seed): row} in `path` that `engine` recorded from the
    files this run has ({(policy, scenario): inputs_fingerprint}), and the keys of the episodes
    recorded only otherwise."""
    rows, stale = {}, set()
    for line in path.read_text().splitlines() if path.exists() else []:
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut by an interruption
        if (r.get("policy"), r.get("scenario")) not in inputs:
            continue  # a policy or scenario this run does not score
        if r.pop("engine", None) != engine or r.pop("inputs", None) != inputs[(r["policy"], r["scenario"])]:
            stale.add((r["policy"], r["scenario"], r["seed"]))
            continue
        r = {k: np.nan if v is None and k not in ("converge_time", "reconfiguration_time") else v
             for k, v in r.items()}
        rows[(r["policy"], r["scenario"], r["seed"])] = r
    return rows, stale - rows.keys()


def atomic_write(path, text):
    """Write text to path (a Path) through a temporary file, so a reader never sees half a file."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
