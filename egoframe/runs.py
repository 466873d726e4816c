"""Past runs under a runs root: ``egoframe runs`` (list them) and ``egoframe report`` (remake a report).

:func:`find_runs` reads each run folder ``<root>/<scenario>/<run-id>/`` (never writing to it):
the resolved ``scenario.yaml`` (seed, models), ``run.log`` (when the last attempt started),
``stages.json`` (``resources.wall_s``) and ``metrics.json`` (the headline figures), and says
its status:

* ``running`` — a live egoframe process holds the run's lock;
* ``failed`` — the last attempt's log says a stage failed (an error);
* ``stopped`` — the last attempt stopped where ``--until`` asked (a later ``egoframe report``
  does not make it complete: the stages after it never ran);
* ``interrupted`` — no ``stages.json`` or no ``report.md``, or either is older than the last
  attempt's ``scenario.yaml`` (that attempt did not finish: Ctrl-C, kill);
* ``budget-limited`` — finished, but a training stopped on a wall-clock cap (not reproducible);
* ``complete`` — finished.

:func:`regenerate_report` reruns the report stage of a run folder on its stage links
(``<stage>`` and ``replicates/r<k>/<stage>``) and the stage timings of its ``stages.json``,
with the pipeline's own report machinery (:class:`egoframe.pipeline.Pipeline`): nothing is
recomputed, and ``metrics.json`` comes out byte for byte as the run wrote it.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import attrs

from .artifacts import pid_alive
from .errors import EgoframeError

_START = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d)\S* INFO \S+: egoframe \S+: scenario \S+ \((.*)\), run \S+\s*$")
STATUSES = ("complete", "budget-limited", "stopped", "failed", "interrupted", "running")
_FAILED = re.compile(r"^\S+ \S+ ERROR \S+: stage .+ failed\s*$")
_STOPPED = re.compile(r"^\S+ \S+ INFO \S+: stopping (after|at) stage \S+ \(--until")


@attrs.frozen
class RunInfo:
    """One run folder, as :func:`find_runs` read it."""

    path: Path
    scenario: str
    run_id: str
    seed: int | None
    started: _dt.datetime | None
    wall_s: float | None
    best_model: str | None
    best_r2_dy: float | None
    task: str | None
    best_controller: str | None
    best_score: float | None
    status: str


def _json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _yaml(path: Path) -> dict[str, Any]:
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        return {}
    return data if isinstance(data, dict) else {}


def last_start(run_dir: Path) -> tuple[_dt.datetime | None, str | None]:
    """(start time, scenario source) of the last attempt recorded in ``run.log``."""
    found: tuple[_dt.datetime | None, str | None] = (None, None)
    try:
        with open(run_dir / "run.log", errors="replace") as f:
            for line in f:
                m = _START.match(line)
                if m:
                    found = (_dt.datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S"), m.group(2))
    except OSError:
        pass
    return found


def last_outcome(run_dir: Path) -> str | None:
    """"failed" or "stopped" when ``run.log``'s last attempt logged a failed stage or a stop at
    ``--until``; None otherwise (or without a log)."""
    outcome = None
    try:
        with open(run_dir / "run.log", errors="replace") as f:
            for line in f:
                if _START.match(line):
                    outcome = None
                elif _FAILED.match(line):
                    outcome = "failed"
                elif outcome is None and _STOPPED.match(line):
                    outcome = "stopped"
    except OSError:
        pass
    return outcome


def _mtime(path: Path) -> float | None:
    try:
        return path.stat().st_mtime
    except OSError:
        return None


def run_status(run_dir: Path, metrics: dict[str, Any] | None = None) -> str:
    """One of :data:`STATUSES` (module docstring)."""
    from .pipeline import RUN_LOCK

    lock = run_dir / RUN_LOCK
    if lock.is_file():
        try:
            pid = int(lock.read_text().strip() or 0)
        except (OSError, ValueError):
            pid = 0
        if pid > 0 and pid_alive(pid):
            return "running"
    outcome = last_outcome(run_dir)
    if outcome is not None:
        return outcome
    began = _mtime(run_dir / "scenario.yaml")
    stages, report = _mtime(run_dir / "stages.json"), _mtime(run_dir / "report.md")
    if stages is None or report is None or (began is not None and (stages < began or report < began)):
        return "interrupted"
    metrics = _json(run_dir / "metrics.json") if metrics is None else metrics
    return "budget-limited" if metrics.get("budget_limited") is True else "complete"


def _finite(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) else None


def headline(metrics: dict[str, Any], models: list[str], tasks: list[str] | None = None,
             ) -> tuple[str | None, float | None, str | None, str | None, float | None]:
    """(best model, its R² dy, task, best controller, its score) from a run's metrics (study
    means; the plain replicate-0 figures for runs made before the study entries). The task is
    the first of ``tasks`` (the scenario's) with results."""
    best_m, best_r2 = None, None
    keys = models or sorted({k.split(".")[3] for k in metrics if k.startswith("study.prediction.all.") and k.endswith(".r2.dy.mean")})
    for m in keys:
        v = _finite(metrics.get(f"study.prediction.all.{m}.r2.dy.mean", metrics.get(f"prediction.all.{m}.r2.dy")))
        if v is not None and (best_r2 is None or v > best_r2):
            best_m, best_r2 = m, v
    task, best_c, best_s = None, None, None
    for t in tasks or []:
        if any(k.startswith(f"control.{t}.") and k.endswith(".score_mean") for k in metrics):
            task = t
            break
    for k, v in metrics.items():
        if not (k.startswith("control.") and k.endswith(".score_mean")):
            continue
        t, _, c = k[len("control.") : -len(".score_mean")].partition(".")
        if not c:  # not control.<task>.<controller>.score_mean: not a figure of this listing
            continue
        if task is not None and t != task:
            continue
        s = _finite(metrics.get(f"study.control.{t}.{c}.score.mean", v))
        if s is not None and (best_s is None or s > best_s):
            task, best_c, best_s = t, c, s
    return best_m, best_r2, task, best_c, best_s


def read_run(run_dir: Path) -> RunInfo:
    run_dir = Path(run_dir)
    scn = _yaml(run_dir / "scenario.yaml")
    metrics = _json(run_dir / "metrics.json")
    stages = _json(run_dir / "stages.json")
    started, _source = last_start(run_dir)
    if started is None and (t := _mtime(run_dir / "scenario.yaml")) is not None:
        started = _dt.datetime.fromtimestamp(t).replace(microsecond=0)
    seed = scn.get("seed")
    wall = (stages.get("resources") or {}).get("wall_s") if isinstance(stages.get("resources"), dict) else None
    models = list(scn["models"]) if isinstance(scn.get("models"), dict) else []
    tasks = [t["plugin"] for t in scn.get("tasks") or [] if isinstance(t, dict) and isinstance(t.get("plugin"), str)]
    bm, br2, task, bc, bs = headline(metrics, models, tasks)
    return RunInfo(
        path=run_dir, scenario=str(scn.get("name") or run_dir.parent.name), run_id=run_dir.name,
        seed=seed if isinstance(seed, int) and not isinstance(seed, bool) else None, started=started, wall_s=_finite(wall),
        best_model=bm, best_r2_dy=br2, task=task, best_controller=bc, best_score=bs, status=run_status(run_dir, metrics),
    )


def _is_run(folder: Path) -> bool:
    return any((folder / n).exists() for n in ("scenario.yaml", "stages.json", "run.log"))


def find_runs(root: Path) -> list[RunInfo]:
    """Every run folder ``<root>/<scenario>/<run-id>/`` (the cache left out), oldest first."""
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise EgoframeError(f"{root}: a file, not a runs folder (give the folder runs are written under: --out, default ./runs)")
    if not root.is_dir():
        raise EgoframeError(f"{root}: no such runs folder (runs are written under --out, default ./runs)")
    out = []
    for scen in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        for run in sorted(p for p in scen.iterdir() if p.is_dir() and not p.name.startswith(".")):
            if _is_run(run):
                out.append(read_run(run))
    return sorted(out, key=lambda r: (r.started or _dt.datetime.min, r.scenario, r.run_id))


def runs_table(runs: list[RunInfo]) -> str:
    """The listing ``egoframe runs`` prints (aligned columns)."""
    rows = [("SCENARIO", "RUN", "SEED", "STARTED", "WALL", "BEST MODEL (R² dy)", "BEST CONTROLLER (score)", "STATUS")]
    for r in runs:
        wall = "—" if r.wall_s is None else (f"{r.wall_s:.0f} s" if r.wall_s < 600 else f"{r.wall_s / 60:.1f} min")
        model = "—" if r.best_model is None else f"{r.best_model} {r.best_r2_dy:.3f}"
        ctrl = "—" if r.best_controller is None else f"{r.task}: {r.best_controller} {r.best_score:.2f}"
        rows.append((r.scenario, r.run_id, "—" if r.seed is None else str(r.seed),
                     r.started.strftime("%Y-%m-%d %H:%M") if r.started else "—", wall, model, ctrl, r.status))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in rows) + "\n"


_UNKNOWN = re.compile(r"^(?:.*?: )?([A-Za-z0-9_.\[\]+-]+): unknown key '([^']+)'")


def _drop(data: Any, dotted: str) -> bool:
    """Remove the entry at ``dotted`` (``a.b[2].c``) from nested data; whether it was there."""
    parts = [int(p) if p.isdigit() else p for p in re.findall(r"[^.\[\]]+", dotted)]
    node = data
    for part in parts[:-1]:
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            return False
    if isinstance(node, dict) and parts and parts[-1] in node:
        del node[parts[-1]]
        return True
    return False


def _scenario_of(data: dict, source: str, registry, echo: Callable[[str], None]):
    """The run's resolved scenario, built again. Settings that this version's plugins no longer
    know (a field removed since the run) are left out, with a note: the report reads none of them
    (its configuration section shows the run's own scenario.yaml)."""
    import copy

    from .errors import ConfigError
    from .scenario import build_scenario

    data = copy.deepcopy(data)
    dropped: list[str] = []
    for _ in range(64):
        try:
            scn = build_scenario(data, source=source, registry=registry)
        except ConfigError as exc:
            unknown = [m.groups() for m in map(_UNKNOWN.match, exc.problems) if m]
            # drop the unknown keys and build again: problems that follow from them (a model that
            # failed to build, so its controller is "unknown") go away; any other problem stays
            if not unknown or not all(_drop(data, path) for path, _key in unknown):
                raise ConfigError(f"the run's scenario.yaml no longer validates with this egoframe: {exc}", exc.problems) from None
            dropped += [path for path, _key in unknown]
            continue
        if dropped:
            echo(f"[report] scenario.yaml settings this version no longer knows, left out: {', '.join(dropped)}")
        return scn
    raise ConfigError("the run's scenario.yaml no longer validates with this egoframe (too many unknown settings)")


def regenerate_report(run_dir: Path, *, registry=None, echo: Callable[[str], None] | None = None) -> Path:
    """Rerun the report stage of the run folder ``run_dir`` from its artifacts (module docstring):
    report.md, report.html, study.md, metrics.json and plots/. Returns ``run_dir``."""
    from .pipeline import Pipeline

    run_dir = Path(run_dir)
    echo = echo or (lambda msg: None)
    if not (run_dir / "scenario.yaml").is_file():
        raise EgoframeError(f"{run_dir}: not a run folder (no scenario.yaml); give a folder like runs/<scenario>/<run-id>")
    from .scenario import parse_yaml

    shown = str(run_dir / "scenario.yaml")
    try:
        data = parse_yaml((run_dir / "scenario.yaml").read_text(), shown)[0]
    except (OSError, UnicodeDecodeError, EgoframeError) as exc:
        raise EgoframeError(f"{exc if isinstance(exc, EgoframeError) else f'{shown}: unreadable ({exc})'}; it is the resolved "
                            "scenario the run wrote: restore it, or run the scenario again") from None
    if not isinstance(data, dict) or not data:
        raise EgoframeError(f"{run_dir / 'scenario.yaml'}: empty or not a scenario mapping; it is the resolved scenario the "
                            "run wrote: restore it, or run the scenario again")
    _started, source = last_start(run_dir)
    scn = _scenario_of(data, source or str(run_dir / "scenario.yaml"), registry, echo)
    pipe = Pipeline(scn, runs_root=run_dir.parent.parent, run_id=run_dir.name, registry=registry, echo=echo)
    pipe.run_dir = run_dir  # the folder given, wherever it lies
    pipe.report_only()  # the stage links, replicates/ and stages.json timings of the folder
    return run_dir


__all__ = ["RunInfo", "STATUSES", "find_runs", "headline", "read_run", "regenerate_report", "run_status", "runs_table"]
