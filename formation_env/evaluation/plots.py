"""Evaluation plots (matplotlib, the optional `plots` extra): PNG files written atomically."""

from __future__ import annotations

import importlib
import os
from pathlib import Path

import numpy as np

CURVE_PERIOD = 1.0  # s between samples of the stored e(t) curve

BAR_METRICS = [("score", "score (0-100)", 1.0), ("formation_error_final", "final formation error (cm)", 100.0),
               ("converge_time", "time to converge (s)", 1.0), ("collisions_robot", "robot-robot contacts", 1.0),
               ("collisions_obstacle", "robot-obstacle contacts", 1.0), ("min_clearance", "min clearance (cm)", 100.0),
               ("success", "success rate (%)", 100.0)]


def pyplot():
    """matplotlib.pyplot on the Agg backend (files only, never a window)."""
    import matplotlib

    matplotlib.use("Agg")
    return importlib.import_module("matplotlib.pyplot")


def save_png(fig, path):
    """Write `fig` to the PNG file `path` atomically (through PATH.tmp.png), then close it."""
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    os.replace(tmp, path)
    pyplot().close(fig)


def write_plots(rows, summary, out):
    """Bar charts (mean +- 95 % CI) per metric and mean e(t) per policy and scenario, in `out`."""
    plt = pyplot()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    policies = list(summary)
    scenarios = [s for s in summary[policies[0]] if s != "all"]
    x = np.arange(len(scenarios))
    width = 0.8 / len(policies)
    for metric, label, scale in BAR_METRICS:
        fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(scenarios)), 3.5))
        for i, p in enumerate(policies):
            means = [(summary[p][s][metric]["mean"] or 0.0) * scale for s in scenarios]
            errs = [(summary[p][s][metric]["ci95"] or 0.0) * scale for s in scenarios]
            ax.bar(x + i * width, means, width, yerr=errs, capsize=2, label=p)
        ax.set_xticks(x + width * (len(policies) - 1) / 2, scenarios, rotation=30, ha="right")
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
        save_png(fig, out / f"{metric}.png")
    for s in scenarios:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        for p in policies:
            curves = [r["error_curve"] for r in rows if r["policy"] == p and r["scenario"] == s and r.get("error_curve")]
            if not curves:
                continue
            n = min(len(c) for c in curves)
            mean = np.nanmean(np.array([c[:n] for c in curves], float), axis=0)
            ax.plot(np.arange(n) * CURVE_PERIOD, 100 * mean, label=p)
        ax.set(xlabel="t (s)", ylabel="formation error e(t) (cm)", yscale="log", title=s)
        ax.legend(fontsize=8)
        save_png(fig, out / f"error_{s}.png")
