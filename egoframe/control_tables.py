"""Markdown tables of the control stage's flat metrics (``control.<task>.<controller>.…``), for the
control stage's ``scores.md`` and the report (no stage module imports another)."""

from __future__ import annotations

from typing import Any


def _cell(v: float | None, pct: bool = False) -> str:
    return "—" if v is None else (f"{100 * v:.0f} %" if pct else f"{v:.3f}")


def goal_table(summary: dict[str, Any], tasks: list[str], names: tuple[str, ...]) -> list[str]:
    """Markdown rows of the goal-reaching measures (tasks with ``final_distance``: goto): success rate,
    the final distance's distribution, the closest approach and the odometry drift, per controller."""
    rows = []
    for t in tasks:
        for n in names:
            p = f"control.{t}.{n}"
            if f"{p}.final_distance_mean" not in summary:
                continue
            def val(key: str, pct: bool = False, p: str = p) -> str:
                return _cell(summary.get(f"{p}.{key}"), pct)
            rows.append(
                f"| {t} | {n} | {val('success_mean', True)} | {val('final_distance_median')} "
                f"[{val('final_distance_min')}, {val('final_distance_max')}] | {val('final_distance_mean')} | "
                f"{val('reached_mean', True)} | {val('closest_distance_median')} | {val('drift_m_mean')} |"
            )
    if not rows:
        return []
    return ["", "Goal reaching (true final position; success: within the task's radius at the end; reached: within it at "
            "some step):", "",
            "| task | controller | success | final distance m, median [min, max] | mean | reached | closest m (median) | drift (m) |",
            "|---|---|---|---|---|---|---|---|", *rows]


__all__ = ["goal_table"]
