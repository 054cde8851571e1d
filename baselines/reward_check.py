"""Does a reward rank policies as the score does? Mean per-robot episode return under a reward,
next to contact events and score per episode, for each policy on each entry of a suite.

    python baselines/reward_check.py --suite standard --seeds 2 --workers 2 \
        --out baselines/results/reward_check

runs every policy (reference, potential_field, go_to_target, random and the plain PPO checkpoint;
an `sb3:` policy is skipped with a message when stable-baselines3 is not installed) on every
entry for seeds 0 .. seeds - 1 under `SCORE_ALIGNED` (or `--config FILE`'s [env.reward] table),
and writes OUT/returns.csv (one row per episode) and OUT/returns.md (means per policy and entry,
plus an `all` row per policy), both atomically. A progress bar is drawn when stderr is a terminal.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import importlib.util
import io
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from formation_env.evaluation.harness import atomic_write, load_suite, progress_bar
from formation_env.evaluation.returns import episode_return
from formation_env.scenarios import SCORE_ALIGNED, RewardWeights
from formation_env.scenarios.loader import tomllib

POLICIES = ["reference", "potential_field", "go_to_target", "random", "sb3:baselines/checkpoints/ppo_random4/model.zip"]
FIELDS = ["policy", "scenario", "seed", "return", "contacts", "score"]


def available(policies):
    """The policies that can run here; an sb3 policy without stable-baselines3 is left out with a
    message on stderr, a missing checkpoint is an error."""
    kept = []
    for name in policies:
        if name.startswith("sb3:"):
            if importlib.util.find_spec("stable_baselines3") is None:
                print(f"skipping {name}: stable-baselines3 is not installed (pip install 'formation-env[rl]')",
                      file=sys.stderr)
                continue
            if not Path(name[4:]).is_file():
                raise SystemExit(f"policy {name!r}: no checkpoint file at {name[4:]}")
        kept.append(name)
    return kept


def reward_from(config):
    """RewardWeights of a training config's [env.reward] table; SCORE_ALIGNED without a config."""
    if config is None:
        return SCORE_ALIGNED
    with open(config, "rb") as f:
        table = tomllib.load(f).get("env", {}).get("reward")
    if table is None:
        raise SystemExit(f"config {config}: no [env.reward] table")
    return RewardWeights(**table)


def _job(job):
    policy, entry, seed, reward = job
    r = episode_return(policy, entry.scenario, seed, reward, **entry.overrides)
    return {"policy": policy, "scenario": entry.label, "seed": seed, "return": r.ret, "contacts": r.contacts,
            "score": r.score}


def run(jobs, workers):
    """The rows of `jobs` (policy, SuiteEntry, seed, RewardWeights), in job order. Progress: a bar
    on a terminal, one line per episode on stderr otherwise (a log still shows how far it got)."""
    bar = progress_bar(len(jobs), "episode")
    rows = []
    with bar, ProcessPoolExecutor(workers) if workers > 1 else contextlib.nullcontext() as pool:
        for row in (pool.map(_job, jobs) if pool else map(_job, jobs)):
            rows.append(row)
            bar.update()
            if bar.disable:
                print(f"[{len(rows)}/{len(jobs)}] {row['policy']} {row['scenario']} seed {row['seed']}: return "
                      f"{row['return']:.1f}, {row['contacts']} contact events", file=sys.stderr, flush=True)
    return rows


def markdown(rows, policies, labels, command):
    """Mean return, contact events and score per policy and entry (and over all entries)."""
    lines = [f"Command: `{command}`", "",
             "| scenario | policy | episodes | return per robot | contact events | score |", "|---|---|---|---|---|---|"]
    for label in labels + ["all"]:
        for p in policies:
            sel = [r for r in rows if r["policy"] == p and label in (r["scenario"], "all")]
            n = len(sel)
            lines.append(f"| {label} | {p} | {n} | {sum(r['return'] for r in sel) / n:.1f} | "
                         f"{sum(r['contacts'] for r in sel) / n:.2f} | {sum(r['score'] for r in sel) / n:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--suite", default="standard")
    ap.add_argument("--seeds", type=int, default=2, help="seeds 0 .. SEEDS - 1 per entry")
    ap.add_argument("--policy", action="append", help="policy name (repeatable); default: the five above")
    ap.add_argument("--config", help="a training config whose [env.reward] weights to use (default SCORE_ALIGNED)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default="baselines/results/reward_check")
    args = ap.parse_args(argv)
    if args.seeds < 1 or args.workers < 1:
        raise SystemExit(f"--seeds and --workers must be >= 1, got {args.seeds} and {args.workers}")
    policies = available(args.policy or POLICIES)
    reward = reward_from(args.config)
    _, entries = load_suite(args.suite)
    jobs = [(p, e, s, reward) for p in policies for e in entries for s in range(args.seeds)]
    rows = run(jobs, args.workers)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, FIELDS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(out / "returns.csv", buf.getvalue())
    command = "python baselines/reward_check.py " + " ".join(argv if argv is not None else sys.argv[1:])
    text = markdown(rows, policies, [e.label for e in entries], command.strip())
    atomic_write(out / "returns.md", text)
    print(text)


if __name__ == "__main__":
    main()
