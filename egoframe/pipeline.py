"""The pipeline: stages with declared inputs, a content-keyed artifact cache and run folders.

Layout under the runs root (``--out``, default ``./runs``)::

    runs/.cache/<stage>-<key>/         a stage's artifacts, complete (renamed in atomically)
    runs/<scenario>/<run-id>/          one run: scenario.yaml (resolved), run.log,
                                       stages.json, <stage> → ../../.cache/<stage>-<key>,
                                       report.md, metrics.json, plots

A stage's key hashes the scenario sections it reads, the keys of its inputs and the code
version, never the scenario's name: two scenarios that agree on gait, data and models
share those artifacts, and a second run (or a run after Ctrl-C / kill) reuses every
artifact that is still valid and resumes at the first missing one.
"""

from __future__ import annotations

import copy
import datetime as _dt
import importlib
import json
import logging
import os
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import attrs
import yaml

from . import __version__
from .errors import ConfigError
from .pipeline_context import StageContext
from .registry import Registry, default_registry
from .scenario import config_hash, scenario_to_data
from .scenario_schema import Scenario
from .seeding import derive_seed

#: bump when an artifact format changes incompatibly (invalidates every cached artifact)
ARTIFACT_VERSION = 1


@attrs.frozen
class StageDef:
    name: str
    module: str  # module with run(ctx)
    inputs: tuple[str, ...]
    #: which parts of the resolved scenario the stage reads (top-level keys or dotted paths;
    #: "-a.b" leaves a.b out of what an earlier entry selected)
    reads: tuple[str, ...]
    doc: str

    def enabled(self, scn: Scenario) -> bool:
        if self.name == "adapt":
            return scn.stages.adapt.enabled
        return True


#: simulator settings that change how fast a result is computed, never the result: left out of
#: cache keys so that tuning them reuses artifacts
NOT_RESULTS = ("-simulator.camera.pyramid_cache",)

STAGES: tuple[StageDef, ...] = (
    # the gait's rollouts read only the torso pose: its key leaves out the sensors' settings
    StageDef("gait", "egoframe.stages.gait", (), ("seed", "simulator", "-simulator.imu", "-simulator.camera", "gait", "randomizers", "stages.gait", "stages.collect.sigma", "stages.collect.max_steps"), "optimise the gait (hill climbing)"),
    StageDef("collect", "egoframe.stages.collect", ("gait",), ("seed", "simulator", *NOT_RESULTS, "textures", "randomizers", "stages.collect"), "collect the dataset"),
    StageDef("train", "egoframe.stages.train", ("collect",), ("seed", "models", "randomizers", "stages.train"), "train every self-model"),
    StageDef("evaluate", "egoframe.stages.evaluate", ("collect", "train"), ("models", "stages.evaluate"), "prediction accuracy on held-out data"),
    StageDef("control", "egoframe.stages.control", ("gait", "train"), ("seed", "simulator", *NOT_RESULTS, "textures", "randomizers", "planner", "tasks", "models", "stages.control"), "MPC task control"),
    StageDef("adapt", "egoframe.stages.adapt", ("gait", "collect", "train"), ("seed", "simulator", *NOT_RESULTS, "textures", "randomizers", "planner", "tasks", "models", "stages.adapt", "stages.collect", "stages.control"), "damage detection and adaptation"),
    StageDef("report", "egoframe.stages.report", ("gait", "collect", "train", "evaluate", "control", "adapt"), ("*",), "metrics.json, report.md and plots"),
)
STAGE_NAMES = tuple(s.name for s in STAGES)


def _select(data: dict, dotted: str) -> Any:
    node: Any = data
    for part in dotted.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    return node


def check_stage_name(name: str, option: str) -> str:
    if name not in STAGE_NAMES:
        import difflib

        close = difflib.get_close_matches(name, STAGE_NAMES, n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise ConfigError(f"{option} {name}: unknown stage; stages: {', '.join(STAGE_NAMES)}{hint}")
    return name


class Pipeline:
    """Runs a scenario's stages in order with caching."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        runs_root: Path = Path("runs"),
        run_id: str | None = None,
        registry: Registry | None = None,
        force: Sequence[str] = (),
        until: str | None = None,
        echo: Callable[[str], None] | None = None,
    ):
        self.scenario = scenario
        self.registry = registry or default_registry()
        self.root = Path(runs_root)
        self.cache = self.root / ".cache"
        self.run_id = run_id or _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        self.run_dir = self.root / scenario.name / self.run_id
        self.until = check_stage_name(until, "--until") if until else None
        forced = [check_stage_name(f, "--force") for f in force]
        # forcing a stage recomputes it and everything downstream of it
        self.forced = set()
        for f in forced:
            self.forced |= self._downstream(f)
        self.echo = echo or (lambda msg: None)
        self.resolved = scenario_to_data(scenario)
        self.keys: dict[str, str] = {}
        self.paths: dict[str, Path] = {}
        self.timings: dict[str, dict[str, Any]] = {}

    def _downstream(self, name: str) -> set[str]:
        out = {name}
        changed = True
        while changed:
            changed = False
            for s in STAGES:
                if s.name not in out and any(i in out for i in s.inputs):
                    out.add(s.name)
                    changed = True
        return out

    def stage_key(self, stage: StageDef) -> str:
        if stage.reads == ("*",):
            reads = self.resolved
        else:
            reads = {r: copy.deepcopy(_select(self.resolved, r)) for r in stage.reads if not r.startswith("-")}
            for r in stage.reads:
                if r.startswith("-"):
                    top, _, rest = r[1:].partition(".")
                    node = reads.get(top)
                    *parents, last = rest.split(".")
                    for part in parents:
                        node = node.get(part) if isinstance(node, dict) else None
                    if isinstance(node, dict):
                        node.pop(last, None)
        inputs = {i: self.keys.get(i) for i in stage.inputs}
        return config_hash(stage.name, reads, inputs, __version__, ARTIFACT_VERSION)[:16]

    # ------------------------------------------------------------------ run
    def run(self) -> Path:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.cache.mkdir(parents=True, exist_ok=True)
        write_atomic(self.run_dir / "scenario.yaml", yaml.safe_dump(self.resolved, sort_keys=False))
        log = self._logger()
        log.info("egoframe %s: scenario %s (%s), run %s", __version__, self.scenario.name, self.scenario.source, self.run_id)
        self._clean_stale_tmp()
        for stage in STAGES:
            if not stage.enabled(self.scenario):
                log.info("stage %s: disabled", stage.name)
                continue
            key = self.stage_key(stage)
            self.keys[stage.name] = key
            if stage.name == "report":
                self._run_report(stage, log)
            else:
                self._run_cached(stage, key, log)
            if self.until == stage.name:
                log.info("stopping after stage %s (--until)", stage.name)
                break
        self._write_stages_json()
        return self.run_dir

    def _ctx(self, stage: StageDef, out: Path, log: logging.Logger) -> StageContext:
        return StageContext(
            scenario=self.scenario,
            registry=self.registry,
            out=out,
            inputs={i: self.paths[i] for i in stage.inputs if i in self.paths},
            seed=derive_seed(self.scenario.seed, "stage", stage.name),
            log=log.getChild(stage.name),
            run_dir=self.run_dir,
        )

    def _run_cached(self, stage: StageDef, key: str, log: logging.Logger) -> None:
        final = self.cache / f"{stage.name}-{key}"
        marker = final / "_stage.json"
        if final.exists() and marker.exists() and stage.name not in self.forced:
            info = json.loads(marker.read_text())
            self.echo(f"[{stage.name}] reusing cached artifacts ({final.name}, made in {info.get('seconds', 0):.1f} s)")
            log.info("stage %s: cached %s", stage.name, final)
            self.timings[stage.name] = {"seconds": info.get("seconds", 0.0), "cached": True}
        else:
            tmp = self.cache / f"{stage.name}-{key}.tmp-{os.getpid()}"
            if tmp.exists():
                shutil.rmtree(tmp)
            tmp.mkdir(parents=True)
            self.echo(f"[{stage.name}] {stage.doc} ...")
            log.info("stage %s: running into %s", stage.name, tmp)
            ctx = self._ctx(stage, tmp, log)
            t0 = time.perf_counter()
            try:
                module = importlib.import_module(stage.module)
                module.run(ctx)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                log.exception("stage %s failed", stage.name)
                raise
            finally:
                ctx.close()
            seconds = time.perf_counter() - t0
            write_atomic(
                tmp / "_stage.json",
                json.dumps({"stage": stage.name, "key": key, "seconds": seconds, "version": __version__, "inputs": {i: self.keys.get(i) for i in stage.inputs}}, indent=1),
            )
            if final.exists():
                shutil.rmtree(final)
            os.replace(tmp, final)
            self.echo(f"[{stage.name}] done in {seconds:.1f} s")
            log.info("stage %s: done in %.1f s", stage.name, seconds)
            self.timings[stage.name] = {"seconds": seconds, "cached": False}
        self.paths[stage.name] = final
        link = self.run_dir / stage.name
        if link.is_symlink() or link.exists():
            if link.is_dir() and not link.is_symlink():
                shutil.rmtree(link)
            else:
                link.unlink()
        os.symlink(os.path.relpath(final, self.run_dir), link)

    def _run_report(self, stage: StageDef, log: logging.Logger) -> None:
        self.echo("[report] writing metrics.json and report.md ...")
        ctx = self._ctx(stage, self.run_dir, log)
        t0 = time.perf_counter()
        module = importlib.import_module(stage.module)
        module.run(ctx, timings=self.timings)
        self.timings["report"] = {"seconds": time.perf_counter() - t0, "cached": False}

    def _write_stages_json(self) -> None:
        data = {
            name: {"key": self.keys.get(name), "path": str(self.paths.get(name, "")), **self.timings.get(name, {})}
            for name in STAGE_NAMES
            if name in self.keys
        }
        write_atomic(self.run_dir / "stages.json", json.dumps(data, indent=1))

    def _clean_stale_tmp(self) -> None:
        for p in self.cache.glob("*.tmp-*"):
            try:
                pid = int(p.name.rsplit("-", 1)[1])
            except ValueError:
                continue
            if not _pid_alive(pid):
                shutil.rmtree(p, ignore_errors=True)

    def _logger(self) -> logging.Logger:
        log = logging.getLogger(f"egoframe.run.{self.scenario.name}.{self.run_id}")
        log.setLevel(logging.INFO)
        log.propagate = False
        if not log.handlers:
            handler = logging.FileHandler(self.run_dir / "run.log")
            handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
            log.addHandler(handler)
        return log


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


__all__ = ["Pipeline", "STAGES", "STAGE_NAMES", "StageDef", "write_atomic"]
