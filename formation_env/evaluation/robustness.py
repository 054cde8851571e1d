"""The robustness study (issue 24): score and success rate of policies against a degradation
(localization noise, sensing range, ...), from a suite whose `[[conditions]]` carry `axes`, a table
{axis name: x value} placing the condition on each axis it belongs to (the nominal condition sits
on all of them). `python -m formation_env.evaluation.robustness --policy P ... --out DIR` scores
the policies and writes DIR/robustness.csv and DIR/robustness.png (mean and 95 % CI over every
episode of every entry at that condition).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .harness import atomic_write, evaluate, mean_ci, suite_path
from .plots import pyplot, save_png
from ..scenarios.loader import tomllib

METRICS = [("score", "score (0-100)", 1.0), ("success", "success rate (%)", 100.0)]
CSV_COLUMNS = ["policy", "axis", "value", "metric", "mean", "ci95", "n"]


def condition_axes(suite):
    """{condition label: {axis name: x value}} of a suite with `[[conditions]]`; a ValueError names
    a suite without them or a condition without `axes`."""
    data = tomllib.loads(suite_path(suite).read_text())
    if "conditions" not in data:
        raise ValueError(f"suite {suite!r} has no [[conditions]]: nothing to plot against")
    axes = {c["label"]: c.get("axes") for c in data["conditions"]}
    bad = [label for label, a in axes.items() if not isinstance(a, dict) or not a]
    if bad:
        raise ValueError(f"suite {suite!r}: conditions {bad} need an axes table {{axis name = x value}}")
    return {label: {k: float(v) for k, v in a.items()} for label, a in axes.items()}


def robustness_table(rows, suite):
    """One dict per (policy, axis, x value, metric) with mean, ci95 (None under 2 episodes) and n,
    over the episodes in `rows` (the harness's) whose entry carries that condition."""
    axes = condition_axes(suite)
    groups = {}
    for r in rows:
        for axis, value in axes[r["scenario"].rsplit("/", 1)[1]].items():
            groups.setdefault((r["policy"], axis, value), []).append(r)
    return [{"policy": p, "axis": axis, "value": value, "metric": m, **mean_ci([float(r[m]) for r in rs])}
            for (p, axis, value), rs in sorted(groups.items(), key=lambda kv: kv[0]) for m, _, _ in METRICS]


def table_csv(table):
    """CSV text of `robustness_table` rows (empty cell for a missing CI)."""
    cell = lambda v: "" if v is None else repr(v) if isinstance(v, float) else str(v)  # noqa: E731
    return "\n".join([",".join(CSV_COLUMNS)] + [",".join(cell(t[c]) for c in CSV_COLUMNS) for t in table]) + "\n"


def plot_table(table, path):
    """One panel per (metric, axis): each policy's mean +- 95 % CI against the axis's x values; an
    infinite x (unlimited range) is drawn one step right of the largest finite one."""
    plt = pyplot()
    axes = sorted({t["axis"] for t in table})
    fig, grid = plt.subplots(len(METRICS), len(axes), figsize=(4.5 * len(axes), 3.2 * len(METRICS)), squeeze=False)
    for col, axis in enumerate(axes):
        finite = sorted({t["value"] for t in table if t["axis"] == axis and math.isfinite(t["value"])})
        beyond = (finite[-1] + (finite[-1] - finite[0]) / max(len(finite) - 1, 1)) if finite else 1.0
        where = lambda v: v if math.isfinite(v) else beyond  # noqa: E731
        for row, (metric, label, scale) in enumerate(METRICS):
            ax = grid[row][col]
            for p in dict.fromkeys(t["policy"] for t in table):
                pts = sorted((where(t["value"]), t["mean"] * scale, (t["ci95"] or 0.0) * scale) for t in table
                             if t["policy"] == p and t["axis"] == axis and t["metric"] == metric)
                ax.errorbar([x for x, _, _ in pts], [y for _, y, _ in pts], [e for _, _, e in pts], capsize=2,
                            marker="o", label=p.removeprefix("sb3:").removeprefix("baselines/checkpoints/")
                            .removesuffix("/model.zip"))
            values = sorted({t["value"] for t in table if t["axis"] == axis})
            ax.set_xticks([where(v) for v in values], [f"{v:g}" if math.isfinite(v) else "unlimited" for v in values])
            ax.set(xlabel=axis, ylabel=label)
    grid[0][0].legend(fontsize=7)
    save_png(fig, path)


def main(argv=None):
    """Score the policies on the suite, then write robustness.csv and robustness.png into --out."""
    ap = argparse.ArgumentParser(prog="python -m formation_env.evaluation.robustness", description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", nargs="+", required=True, help="registered names or sb3:PATH checkpoints")
    ap.add_argument("--suite", default="robustness", help="a suite with [[conditions]] carrying axes")
    ap.add_argument("--episodes", type=int, default=10, help="seeds per entry and condition")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    try:
        condition_axes(args.suite)
        rows, _ = evaluate(args.policy, args.suite, args.episodes, args.seed, args.out, args.workers)
    except ValueError as err:
        ap.error(str(err))
    table = robustness_table(rows, args.suite)
    atomic_write(args.out / "robustness.csv", table_csv(table))
    plot_table(table, args.out / "robustness.png")
    print(f"wrote {args.out / 'robustness.csv'} and {args.out / 'robustness.png'}", file=sys.stderr)


if __name__ == "__main__":
    main()
