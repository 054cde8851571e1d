"""Regenerate the result tables with the evaluation harness (nothing here is typed by hand).

    python baselines/make_results.py --suite paper --suite standard --episodes 20 --workers 2 \
        --policy reference --policy go_to_target --policy potential_field --policy random \
        --out baselines/results --markdown docs/scoring.md

For each suite: OUT/SUITE/episodes.csv, summary.json, plots/*.png (the harness's files), and a
markdown table of every policy on every scenario written between the markers
`<!-- BEGIN RESULTS: SUITE -->` / `<!-- END RESULTS: SUITE -->` of each --markdown file
(appended at the end when the markers are missing).
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

from formation_env.evaluation import evaluate
from formation_env.evaluation.harness import atomic_write

COLUMNS = [("score", "score", 1.0, "{:.1f}"), ("success", "success %", 100.0, "{:.0f}"),
           ("formation_error_mean", "e mean (cm)", 100.0, "{:.1f}"),
           ("formation_error_final", "e final (cm)", 100.0, "{:.2f}"),
           ("converge_time", "t conv (s)", 1.0, "{:.1f}"),
           ("reconfiguration_time", "t reconf (s)", 1.0, "{:.1f}"),
           ("collisions_robot", "robot contacts", 1.0, "{:.2f}"),
           ("collisions_obstacle", "obstacle contacts", 1.0, "{:.2f}"),
           ("collision_free", "contact-free %", 100.0, "{:.0f}"),
           ("min_clearance", "min clearance (cm)", 100.0, "{:.1f}")]


def cell(stat, scale, fmt):
    """'mean ± ci' of a summary entry (n/a when no episode had a value)."""
    if stat["mean"] is None:
        return "n/a"
    text = fmt.format(stat["mean"] * scale)
    if stat["ci95"] is not None:
        text += " ± " + fmt.format(stat["ci95"] * scale)
    if stat["n"] and stat["n"] < stat.get("episodes", stat["n"]):
        text += f" (n={stat['n']})"
    return text


def markdown_table(summary, suite, episodes, command):
    """A markdown table: one row per (scenario, policy), mean ± 95 % CI over episodes."""
    policies = list(summary)
    scenarios = [s for s in summary[policies[0]] if s != "all"] + ["all"]
    head = "| scenario | policy | " + " | ".join(h for _, h, _, _ in COLUMNS) + " |"
    lines = [f"Suite `{suite}`, {episodes} seeds per scenario, mean ± 95 % CI. Command: `{command}`", "",
             head, "|" + "---|" * (len(COLUMNS) + 2)]
    for s in scenarios:
        for p in policies:
            m = summary[p][s]
            for key in m:
                m[key]["episodes"] = m["score"]["n"]
            lines.append(f"| {s} | {p} | " + " | ".join(cell(m[k], sc, f) for k, _, sc, f in COLUMNS) + " |")
    return "\n".join(lines) + "\n"


def insert(path, suite, table):
    """Replace (or append) the marked results block for `suite` in a markdown file, atomically."""
    path = Path(path)
    text = path.read_text() if path.exists() else ""
    begin, end = f"<!-- BEGIN RESULTS: {suite} -->", f"<!-- END RESULTS: {suite} -->"
    block = f"{begin}\n{table}{end}"
    if begin in text and end in text:
        text = re.sub(re.escape(begin) + ".*?" + re.escape(end), lambda _: block, text, flags=re.S)
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    atomic_write(path, text)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--suite", action="append", required=True)
    parser.add_argument("--policy", action="append", required=True)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="baselines/results")
    parser.add_argument("--markdown", action="append", default=[])
    args = parser.parse_args(argv)
    for suite in args.suite:
        start = time.time()
        out = Path(args.out) / Path(suite).stem
        command = (f"formation-env evaluate {' '.join('--policy ' + p for p in args.policy)} --suite {suite} "
                   f"--episodes {args.episodes} --seed {args.seed} --workers {args.workers} --out {out} --plots")
        _, summary = evaluate(args.policy, suite, args.episodes, args.seed, out, args.workers, plots=True)
        table = markdown_table(summary, Path(suite).stem, args.episodes, command)
        (out / "table.md").write_text(table)
        for md in args.markdown:
            insert(md, Path(suite).stem, table)
        print(f"{suite}: {time.time() - start:.0f} s, table in {out / 'table.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
