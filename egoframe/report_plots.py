"""The report's own figures, drawn from metrics.json's study entries (nothing recomputed).

* :func:`prediction_rmse_plot` — RMSE of dx, dy (mm) and dyaw (deg) per terrain, one bar per
  model with its interval as a whisker (``study.prediction.<terrain>.<model>.rmse.<o>.{mean,lo,hi}``);
* :func:`control_score_plot` — each controller's score with its interval, one panel per task
  (``study.control.<task>.<controller>.score.{mean,lo,hi}``).

Colours come from :mod:`egoframe.palette` (the same model, the same colour in every figure).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .palette import controller_colour, model_colour

#: (output, axis label, scale from SI)
RMSE_OUTPUTS = (("dx", "dx RMSE (mm)", 1000.0), ("dy", "dy RMSE (mm)", 1000.0), ("dyaw", "dyaw RMSE (deg)", 180 / np.pi))


def prediction_terrains(metrics: dict[str, Any], models: Sequence[str]) -> list[str]:
    """Terrains with study RMSE entries for every model, in first-seen order ("all" last)."""
    pre, post = "study.prediction.", ".rmse.dx.mean"
    found: dict[str, None] = {}
    for k in metrics:
        if k.startswith(pre) and k.endswith(post):
            mid = k[len(pre) : -len(post)]
            for m in models:
                if mid.endswith("." + m):
                    found[mid[: -len(m) - 1]] = None
    terrains = [t for t in found if all(f"{pre}{t}.{m}{post}" in metrics for m in models)]
    return sorted(terrains, key=lambda t: (t == "all", t == "heldout_texture"))


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def prediction_rmse_plot(path: Path, metrics: dict[str, Any], models: Sequence[str], level: float = 0.95) -> bool:
    """Write the per-terrain RMSE bar chart; False (nothing written) without study entries."""
    terrains = prediction_terrains(metrics, models)
    if not terrains or not models:
        return False
    plt = _pyplot()
    width_in = min(15.0, 3 * max(3.2, 0.22 * len(terrains) * len(models) + 1.0))
    fig, axes = plt.subplots(1, 3, figsize=(width_in, 3.8), squeeze=False)
    width = 0.8 / len(models)
    x = np.arange(len(terrains))
    for ax, (o, label, scale) in zip(axes[0], RMSE_OUTPUTS):
        for i, m in enumerate(models):
            vals = np.array([[metrics[f"study.prediction.{t}.{m}.rmse.{o}.{f}"] for f in ("mean", "lo", "hi")] for t in terrains]) * scale
            err = np.abs(np.stack([vals[:, 0] - vals[:, 1], vals[:, 2] - vals[:, 0]]))
            ax.bar(x - 0.4 + (i + 0.5) * width, vals[:, 0], width, yerr=err, capsize=2, color=model_colour(m), label=m,
                   error_kw={"lw": 0.8})
        ax.set_xticks(x, [t.replace("heldout_texture", "held-out\ntexture") for t in terrains], fontsize=8)
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"Prediction error per terrain (test split): mean over replicates, {100 * level:g} % interval", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    _save(fig, path)
    return True


def control_entries(metrics: dict[str, Any], tasks: Sequence[str]) -> dict[str, list[str]]:
    """task → controllers with study score entries (metrics order)."""
    out: dict[str, list[str]] = {}
    for task in tasks:
        pre = f"study.control.{task}."
        out[task] = [k[len(pre) : -len(".score.mean")] for k in metrics if k.startswith(pre) and k.endswith(".score.mean")]
    return {t: c for t, c in out.items() if c}


def control_score_plot(path: Path, metrics: dict[str, Any], tasks: Sequence[str], level: float = 0.95) -> bool:
    """Write the control score chart; False (nothing written) without study entries."""
    entries = control_entries(metrics, tasks)
    if not entries:
        return False
    plt = _pyplot()
    n = max(len(c) for c in entries.values())
    fig, axes = plt.subplots(1, len(entries), figsize=(max(6.4, 4.6 * len(entries)), 0.45 * n + 1.6), squeeze=False)
    for ax, (task, ctrls) in zip(axes[0], entries.items()):
        for j, c in enumerate(ctrls):
            mean, lo, hi = (metrics[f"study.control.{task}.{c}.score.{f}"] for f in ("mean", "lo", "hi"))
            ax.errorbar([mean], [j], xerr=[[max(mean - lo, 0.0)], [max(hi - mean, 0.0)]], fmt="o", color=controller_colour(c),
                        capsize=3, lw=1.5, ms=6)
        ax.set_yticks(range(len(ctrls)), ctrls, fontsize=8)
        ax.invert_yaxis()
        ax.axvline(0.0, color="k", lw=0.6, alpha=0.5)
        ax.set_xlabel("task score (higher is better)")
        ax.set_title(task, fontsize=10)
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle(f"Control score: mean over episodes and replicates, {100 * level:g} % interval", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    _save(fig, path)
    return True


__all__ = ["control_entries", "control_score_plot", "prediction_rmse_plot", "prediction_terrains"]


def _save(fig, path: Path) -> None:
    """Save and close ``fig`` as PNG through a temporary file renamed over ``path`` (never written through a link)."""
    from .pipeline import replace_atomic

    try:
        replace_atomic(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"), ".png")
    finally:
        _pyplot().close(fig)
