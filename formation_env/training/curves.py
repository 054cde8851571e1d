"""Learning curves over training seeds, as papers show them: the evaluation score against
robot transitions and against wall time, mean and 95 % Student-t interval over the runs.

    python -m formation_env.training.curves RUN_SEED0 RUN_SEED1 RUN_SEED2 --out DIR [--reference 78.6]

Each RUN is a `formation-env train` output directory; its eval.csv (the [eval] table's scores on
seeds kept apart from the suites') gives one curve. Runs of one config evaluate at the same
transition counts; a count some run has not reached yet is left out. Writes DIR/learning_curve.csv
and DIR/learning_curve.png.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
from pathlib import Path

import numpy as np

from ..evaluation.harness import atomic_write, mean_ci
from ..evaluation.plots import pyplot, save_png

COLUMNS = ("timesteps", "wall_s_mean", "score_mean", "score_ci95", "runs")


def read_curve(run):
    """{timesteps: (wall_s, score)} of a training run directory's eval.csv."""
    path = Path(run) / "eval.csv"
    if not path.exists():
        raise FileNotFoundError(f"{run}: no eval.csv (a run with an [eval] table writes one)")
    return {int(r["timesteps"]): (float(r["wall_s"]), float(r["score"])) for r in csv.DictReader(path.open())}


def learning_curve(runs):
    """Rows (dicts of COLUMNS plus score_seedK per run) at every transition count all `runs` reached."""
    curves = [read_curve(r) for r in runs]
    common = sorted(set.intersection(*(set(c) for c in curves)))
    rows = []
    for steps in common:
        walls, scores = zip(*(c[steps] for c in curves))
        stat = mean_ci(scores)
        row = {"timesteps": steps, "wall_s_mean": float(np.mean(walls)), "score_mean": stat["mean"],
               "score_ci95": stat["ci95"] if stat["ci95"] is not None else "", "runs": len(runs)}
        rows.append(row | {f"score_run{k}": s for k, s in enumerate(scores)})
    return rows


def write_curve(rows, out, reference=None, label="learned policy"):
    """DIR/learning_curve.csv and .png of `learning_curve` rows; `reference` (a score) is drawn as
    a dashed line. Returns the two paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, list(rows[0]) if rows else COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(out / "learning_curve.csv", buf.getvalue())
    fig, axes = pyplot().subplots(1, 2, figsize=(11, 3.6), sharey=True)
    mean = np.array([r["score_mean"] for r in rows], float)
    half = np.array([r["score_ci95"] if r["score_ci95"] != "" else 0.0 for r in rows], float)
    runs = rows[0]["runs"] if rows else 0
    for ax, key, xlabel in ((axes[0], "timesteps", "robot transitions"), (axes[1], "wall_s_mean", "wall time (s)")):
        x = np.array([r[key] for r in rows], float)
        ax.plot(x, mean, marker="o", label=f"{label}, mean of {runs} seed{'s' * (runs != 1)}")
        ax.fill_between(x, mean - half, mean + half, alpha=0.25, label="95 % CI")
        if reference is not None:
            ax.axhline(reference, ls="--", c="k", lw=1, label=f"reference controller ({reference:g})")
        ax.set(xlabel=xlabel, ylim=(0, 100))
    axes[0].set_ylabel("score (evaluation seeds)")
    axes[0].legend(loc="lower right", fontsize=8)
    save_png(fig, out / "learning_curve.png")
    return out / "learning_curve.csv", out / "learning_curve.png"


def main(argv=None):
    """Command line: RUN... --out DIR [--reference SCORE] [--label TEXT]."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", help="training output directories (one per seed)")
    parser.add_argument("--out", required=True, help="where learning_curve.csv and .png go")
    parser.add_argument("--reference", type=float, default=None, help="the reference controller's score, drawn as a line")
    parser.add_argument("--label", default="learned policy", help="legend label of the curve")
    args = parser.parse_args(argv)
    rows = learning_curve(args.runs)
    if not rows:
        parser.error("the runs share no evaluation point")
    for path in write_curve(rows, args.out, args.reference, args.label):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
