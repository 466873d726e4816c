"""The pipeline: stages with declared inputs, a content-keyed artifact cache and run folders.

Layout under the runs root (``--out``, default ``./runs``)::

    runs/.cache/<stage>-<key>/         a stage's artifacts, complete (renamed in atomically)
    runs/<scenario>/<run-id>/          one run: scenario.yaml (resolved), run.log,
                                       stages.json, <stage> → ../../.cache/<stage>-<key>,
                                       report.md, metrics.json, plots

A stage's key hashes the scenario sections it reads, the keys of its inputs, the code
version and the code of the plugins it uses, never the scenario's name: two scenarios that
agree on gait, data and models share those artifacts, and a second run (or a run after
Ctrl-C / kill) reuses every artifact that is still valid and resumes at the first missing one.

Plugin code
-----------

Changing an installed plugin's code or version reruns exactly the stages that use it. For
every component named in the sections a stage reads (``simulator``, ``textures``,
``randomizers``, ``gait``, ``models``, ``planner``, ``tasks``, ``executor``: the section's
registry kind and each entry's ``plugin``), the key holds the component's *code identity*
(:meth:`Registry.code_identity`, :mod:`egoframe.code_identity`): the name and version of the
distribution that registered it and, for egoframe's own built-in plugins (whose version is
egoframe's and does not change with their code) and for third-party code installed from a
local folder (editable or ``pip install ./dir``) or not installed at all, a sha256 of every
``*.py`` file of the component's top-level package. A release installed from a package index
is identified by its version alone. Stages downstream inherit the change through their
inputs' keys (evaluate reruns after a model plugin changes because train did).

The *core* (the ``egoframe`` package, which every stage runs) is deliberately not hashed:
hashing it would invalidate every cache on every commit of the core. Its code is identified
by ``egoframe.__version__`` and :data:`ARTIFACT_VERSION`: bump the version (or the artifact
version) when a change of the core changes results. The computation imports nothing (a
probed plugin stays deferred) and only calls ``stat`` on files already hashed in this process:
computing all seven stage keys of the main scenario (``scenarios/forward_rug.yaml``) takes
≈ 10 ms on the 2-core development machine (≈ 9 ms of it the code identities), 12–18 ms for
the first computation in a process, which hashes the plugins' sources
(``benchmarks/bench_stage_keys.py``).

Stages
------

The stages are registered components (:mod:`egoframe.stage_def`): every plugin's
``egoframe_stages`` hook adds its own, egoframe's (gait → collect → train → evaluate → control
→ odometry → adapt → report) through the built-in plugin :mod:`egoframe.stages.plugin`. A pipeline runs
every registered stage in the order of their inputs (:func:`stage_table`); :func:`run_stage`
runs one stage into a folder of one's choosing (benchmarks, experiments). A stage from
outside egoframe's core package has its own code identity in its key (its distribution,
version and, for local code, a hash of its package's source), as a component has.

Declared reads
--------------

A stage sees only the scenario sections it declares in :attr:`StageDef.reads`: the
:class:`~egoframe.pipeline_context.StageContext` the pipeline hands it carries a
:class:`~egoframe.pipeline_context.ScenarioView` that raises
:class:`~egoframe.pipeline_context.UndeclaredReadError` on any other section, so a setting
that is not in the key can never change a result silently (the rules — dotted entries,
``-`` exclusions, ``"*"`` — are in the view's docstring).

Replicates (``study.replicates: N``): replicate 0 is the plain run; replicates 1 … N−1 rerun
the replicated stages (:attr:`StageDef.replicate`: train, evaluate, control, and collect when
``study.share_dataset`` is false) with seeds of their own (:func:`egoframe.seeding.stage_seed`), each cached under a key
that names its replicate, linked as ``replicates/r<k>/<stage>`` in the run folder. With
``study.parallel`` they run as jobs of the scenario's executor (local processes or Ray);
either way every replicate gives the same bytes. The report stage sees every replicate.

Safety guarantees
-----------------

* **Paths.** A run id is letters, digits, ``-``, ``_`` and ``.``, not starting with ``.``, at most
  100 characters (:func:`check_run_id`; the scenario name obeys the same rule). Every path the
  pipeline writes is checked with ``Path.resolve()`` to lie inside the runs root (the cache's
  paths inside ``<root>/.cache``, which may itself be a symbolic link to another disk). The
  stage links of a run folder only ever replace a symbolic link that points into the cache
  (one the pipeline made); a real file or folder in the way — or a link elsewhere — is never
  deleted: the run stops with a message naming it. Links are swapped in atomically.
* **Integrity.** A completed stage's ``_stage.json`` records the sha256 and size of each of its
  files; a cached stage is verified when a run reuses it (:mod:`egoframe.artifacts` explains
  the cost tiers) and a missing or changed file is an ArtifactError: "rerun with --force STAGE".
* **Input files.** Stage keys hash the *content* of the files a configuration names in the
  fields listed in :data:`FILE_FIELDS` (``path`` of an image texture, ``urdf`` of the dart
  simulator), wherever such a field appears in the sections the stage reads: an edited image
  reruns collect. Files a file refers to are not followed here: the dart simulator's
  configuration carries a digest of its URDF's meshes (``urdf_files_digest``). A plugin whose
  configuration names an input file should call that field ``path`` (or add its name to
  :data:`FILE_FIELDS`). Scenarios without such fields keep the keys they had.
* **Concurrency.** A stage key is computed under an exclusive lock
  (``.cache/<stage>-<key>.lock``, ``fcntl.flock``): a second run on the same cache waits for the
  first and then reuses its result. A recomputed folder replaces the old one atomically (old
  renamed aside, new renamed in, old deleted). One run folder is used by one process at a time
  (``<run>/.run.lock``): the same run id twice at once is refused.
* **Faults.** A failed stage closes its executor (waiting for its workers) *before* deleting its
  temporary folder, so no worker re-creates it. A full disk (ENOSPC, also inside a worker's
  error) is reported as "disk full at STAGE (needs ≈ N MB …, free M MB …)" with no temporary
  folder left behind.
* **Executors.** While a run is in progress ``$EGOFRAME_CACHE_DIR`` names its cache (absolute):
  executors put their scratch files there (the Ray executor its ``_temp_dir``).
"""

from __future__ import annotations

import contextlib
import copy
import datetime as _dt
import json
import logging
import os
import re
import shutil
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

from . import __version__
from .artifacts import MARKER, DiskFullError, FileLock, file_digest, folder_size, is_disk_full, pid_alive, read_marker, record_folder, verify_folder
from .errors import ArtifactError, ConfigError, EgoframeError
from .pipeline_context import StageContext
from .registry import Registry, default_registry, resolve
from .scenario import config_hash, scenario_to_data
from .scenario_schema import TOP_LEVEL, Scenario
from .seeding import stage_seed
from .stage_def import StageDef, order_stages

#: bump when an artifact format changes incompatibly (invalidates every cached artifact)
ARTIFACT_VERSION = 1


def stage_table(registry: Registry | None = None) -> tuple[StageDef, ...]:
    """The registered stages of ``registry`` (default: the installed plugins') in pipeline order,
    a final stage's ``"*"`` inputs spelled out; a ConfigError naming the plugins when two claim
    one name, an input names no stage, the inputs form a cycle or a ``reads`` entry is invalid."""
    registry = registry or default_registry()
    conflicts = registry.stage_conflicts()
    if conflicts:
        name, claims = next(iter(sorted(conflicts.items())))
        who = " and ".join(s.who() for s in claims)
        raise ConfigError(f"stage '{name}' is registered more than once: {who}; uninstall or disable one")
    stages = order_stages(registry.stages())
    from .pipeline_context import read_tree

    for s in stages:
        bad = [r for r in s.reads if r != "*" and r.lstrip("-").split(".")[0] not in TOP_LEVEL]
        if bad:
            raise ConfigError(f"{s.who()}: reads {', '.join(map(repr, bad))}: not a scenario section (sections: {', '.join(TOP_LEVEL)})")
        try:
            read_tree(s.name, s.reads)
        except ValueError as exc:
            raise ConfigError(f"{s.who()}: {exc}") from None
    return stages


def stage_names(registry: Registry | None = None) -> tuple[str, ...]:
    """The names of :func:`stage_table`, in pipeline order."""
    return tuple(s.name for s in stage_table(registry))


def __getattr__(name: str) -> Any:
    # STAGES / STAGE_NAMES: the default registry's stages, as older code read them (a pipeline
    # uses its own registry's: ``Pipeline.stages``)
    if name == "STAGES":
        return stage_table()
    if name == "STAGE_NAMES":
        return stage_names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


#: scenario sections that name components → their registry kind
COMPONENT_SECTIONS = {top: kind for top, (kind, _need, _help) in TOP_LEVEL.items() if kind is not None}

#: configuration fields that name an input file: stage keys hash the file's content
#: (see the module docstring, "Input files")
FILE_FIELDS = ("path", "urdf")

#: environment variable naming the cache folder of the run in progress (for executors' scratch files)
CACHE_ENV = "EGOFRAME_CACHE_DIR"

#: lock file of a run folder (present only while a process runs it)
RUN_LOCK = ".run.lock"

_RUN_ID = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,99}")


def check_run_id(run_id: Any) -> str:
    """``run_id`` if it is a safe folder name (letters, digits, - _ . ; not starting with '.';
    at most 100 characters), else a ConfigError."""
    if not isinstance(run_id, str) or not _RUN_ID.fullmatch(run_id):
        shown = repr(run_id) if not isinstance(run_id, str) or len(run_id) <= 120 else repr(run_id[:120]) + "…"
        raise ConfigError(
            f"--run-id {shown}: a run id names a folder under the runs root: use letters, digits, '-', '_' and '.' "
            "only, not starting with '.', at most 100 characters"
        )
    return run_id


def _file_fields(node: Any, where: str, out: dict[str, str]) -> None:
    """Content digests of the files named by :data:`FILE_FIELDS` anywhere in ``node``."""
    if isinstance(node, dict):
        for k, v in node.items():
            at = f"{where}.{k}" if where else str(k)
            if k in FILE_FIELDS and isinstance(v, str) and v:
                out[at] = file_digest(v)
            else:
                _file_fields(v, at, out)
    elif isinstance(node, list | tuple):
        for i, v in enumerate(node):
            _file_fields(v, f"{where}[{i}]", out)


def _select(data: dict, dotted: str) -> Any:
    node: Any = data
    for part in dotted.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    return node


def components_read(stage: StageDef, resolved: dict) -> list[tuple[str, str]]:
    """(registry kind, plugin name) of every component in the sections ``stage`` reads (a
    component section counts whole, whatever sub-keys a ``-`` entry leaves out of the key)."""
    if stage.reads == ("*",):
        tops = list(COMPONENT_SECTIONS)
    else:
        tops = [r.split(".")[0] for r in stage.reads if not r.startswith("-")]
    out: list[tuple[str, str]] = []
    for top in dict.fromkeys(tops):
        kind = COMPONENT_SECTIONS.get(top)
        node = resolved.get(top)
        if kind is None or node is None:
            continue
        items = node.values() if top == "models" and isinstance(node, dict) else node if isinstance(node, list) else [node]
        out += [(kind, item["plugin"]) for item in items if isinstance(item, dict) and isinstance(item.get("plugin"), str)]
    return out


def check_stage_name(name: str, option: str, names: Sequence[str] | None = None) -> str:
    """``name`` if it names a stage (``names``, default: the installed plugins'), else a ConfigError."""
    names = stage_names() if names is None else tuple(names)
    if name not in names:
        import difflib

        close = difflib.get_close_matches(name, names, n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise ConfigError(f"{option} {name}: unknown stage; stages: {', '.join(names)}{hint}")
    return name


def is_core_stage(stage: StageDef) -> bool:
    """A stage whose function lives in egoframe's core package (identified by its version alone)."""
    from .code_identity import CORE_PACKAGE, module_of

    module = module_of(stage.run_ref()) or ""
    return module.split(".")[0] == CORE_PACKAGE


def stage_function(stage: StageDef, registry: Registry | None = None, what: str = "run") -> Callable[..., Any]:
    """The stage's ``run`` (or ``enabled``) function, imported now. A probed plugin's stage whose
    reference does not import on its own (a function defined inside another) is looked up
    in its plugin, imported here for that."""
    ref = stage.run_ref() if what == "run" else getattr(stage, what)
    try:
        return resolve(ref)
    except (ImportError, AttributeError) as exc:
        if stage.deferred and registry is not None:
            live = registry.stage(stage.name)
            if not live.deferred:
                return stage_function(live, None, what)
        raise ConfigError(f"{stage.who()}: its {what} function {ref!r} cannot be imported: {type(exc).__name__}: {exc}") from exc


def stage_config(stage: StageDef, scenario: Any) -> Any:
    """What a stage gets as ``ctx.config``: its settings ``stages.<name>`` of ``scenario`` (a
    view: read through the stage's declared reads) when the scenario has them (a built-in stage's
    always; an outside stage's when the scenario gives them: ``Scenario.stage_settings``), else an
    instance of its config class with the defaults; None without a config class."""
    if stage.config is None:
        return None
    own = _own_settings(stage.name, scenario)
    if own is not None:
        return own
    return resolve(stage.config)()


def _own_settings(name: str, scenario: Any) -> Any:
    import attrs

    from .pipeline_context import ScenarioView

    full = scenario._obj if isinstance(scenario, ScenarioView) else scenario
    stages = getattr(full, "stages", None)
    if stages is not None and attrs.has(type(stages)) and name in attrs.fields_dict(type(stages)):
        return getattr(scenario.stages, name)  # through the view: the stage must declare stages.<name>
    given = getattr(full, "stage_settings", None) or {}
    if name not in given:
        return None
    if not isinstance(scenario, ScenarioView):  # reads "*", or no view
        return given[name]
    # an outside stage's settings, through the same rules: it must declare stages.<name> (or a part of it)
    tree = scenario._tree.get("stages")
    sub = tree if tree is True else tree.get(name) if isinstance(tree, dict) else None
    if sub is None:
        from .pipeline_context import UndeclaredReadError

        raise UndeclaredReadError(
            f"stage {scenario._stage} reads its settings stages.{name}, which it does not declare in reads; add "
            f"'stages.{name}' to its StageDef.reads so that they are part of its cache key")
    return given[name] if sub is True else ScenarioView(given[name], sub, scenario._stage, f"stages.{name}")


class Pipeline:
    """Runs a scenario's stages in order with caching.

    ``stages``: the registry's stages in pipeline order (:func:`stage_table`)."""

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
        self.stages: tuple[StageDef, ...] = stage_table(self.registry)
        self.stage_names: tuple[str, ...] = tuple(s.name for s in self.stages)
        self.root = Path(runs_root)
        self.cache = self.root / ".cache"
        self.run_id = check_run_id(run_id) if run_id is not None else _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        self.run_dir = self.root / scenario.name / self.run_id
        self.until = check_stage_name(until, "--until", self.stage_names) if until else None
        forced = [check_stage_name(f, "--force", self.stage_names) for f in force]
        # forcing a stage recomputes it and everything downstream of it
        self.forced = set()
        for f in forced:
            self.forced |= self._downstream(f)
        self.echo = echo or (lambda msg: None)
        self.resolved = scenario_to_data(scenario)
        self.keys: dict[str, str] = {}
        self._enabled_memo: dict[str, bool] = {}
        self.paths: dict[str, Path] = {}
        self.timings: dict[str, dict[str, Any]] = {}
        #: replicate k ≥ 1 → its stage keys, paths and timings (replicate 0 is keys/paths/timings)
        self.replicate_keys: dict[int, dict[str, str]] = {}
        self.replicate_paths: dict[int, dict[str, Path]] = {}
        self.replicate_timings: dict[int, dict[str, dict[str, Any]]] = {}

    def _downstream(self, name: str) -> set[str]:
        out = {name}
        changed = True
        while changed:
            changed = False
            for s in self.stages:
                if s.name not in out and any(i in out for i in s.inputs):
                    out.add(s.name)
                    changed = True
        return out

    def replicated(self) -> tuple[str, ...]:
        """Names of the stages each replicate reruns (:attr:`StageDef.replicate`), in pipeline order."""
        wanted = ("yes",) if self.scenario.study.share_dataset else ("yes", "unshared")
        return tuple(s.name for s in self.stages if s.replicate in wanted)

    def stage(self, name: str) -> StageDef:
        """The stage ``name`` of this pipeline."""
        check_stage_name(name, "stage", self.stage_names)
        return next(s for s in self.stages if s.name == name)

    def stage_key(self, stage: StageDef, replicate: int = 0, keys: dict[str, str] | None = None) -> str:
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
        keys = self.keys if keys is None else keys
        inputs = {i: keys.get(i) for i in stage.inputs}
        parts: tuple[Any, ...] = (stage.name, reads, inputs, __version__, ARTIFACT_VERSION, ("code", self.code_identities(stage)))
        if replicate:
            parts += (("replicate", int(replicate)),)
        files: dict[str, str] = {}
        _file_fields(reads, "", files)
        if files:  # only then: scenarios without input files keep their keys
            parts += (("files", files),)
        return config_hash(*parts)[:16]

    def code_identities(self, stage: StageDef) -> dict[str, Any]:
        """``"kind:name"`` → code identity (:meth:`Registry.code_identity`) of every component
        named in the sections ``stage`` reads (module docstring, "Plugin code")."""
        out: dict[str, Any] = {}
        for kind, name in components_read(stage, self.resolved):
            tag = f"{kind}:{name}"
            if tag not in out:
                out[tag] = self.registry.code_identity(kind, name)
        if not is_core_stage(stage):  # a stage from outside the core: its own code too
            from .code_identity import component_identity

            out[f"stage:{stage.name}"] = component_identity(stage.distribution or "?", stage.version or "?", stage.run_ref(), stage.config)
        return out

    # ------------------------------------------------------------------ run
    def run(self) -> Path:
        self._t0 = time.perf_counter()
        self._check_inside(self.run_dir, self.root)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.cache.mkdir(parents=True, exist_ok=True)
        self._check_inside(self.run_dir, self.root)
        run_lock = FileLock(self.run_dir / RUN_LOCK)
        if not run_lock.acquire(wait=False):
            raise ConfigError(
                f"run '{self.run_id}' of scenario '{self.scenario.name}' ({self.run_dir}) is in use by another egoframe "
                f"process (pid {run_lock.holder() or '?'}); wait for it to finish or choose another --run-id"
            )
        try:
            with _cache_env(self.cache):
                return self._run_stages()
        except OSError as exc:
            if is_disk_full(exc):
                raise DiskFullError(self._disk_full_message("the run folder", 0)) from exc
            raise
        finally:
            run_lock.release()

    def _run_stages(self) -> Path:
        text = yaml.safe_dump(self.resolved, sort_keys=False)
        dropped = self._drop_stale(text)  # before scenario.yaml is written: an interrupted drop is redone
        self._write(self.run_dir / "scenario.yaml", text)
        log = self._logger()
        log.info("egoframe %s: scenario %s (%s), run %s", __version__, self.scenario.name, self.scenario.source, self.run_id)
        if dropped:
            log.info("the run folder held another configuration: dropped %s (cached artifacts are kept)", ", ".join(dropped))
        self._clean_stale_tmp()
        for stage in self.stages:
            if not self._enabled(stage):
                log.info("stage %s: disabled", stage.name)
                if self.until == stage.name:  # nothing to run, but the run still ends here
                    if self._stops_early(stage):
                        log.info("stopping at stage %s (--until; the stage is disabled)", stage.name)
                    self._run_replicates(log)
                    break
                continue
            if stage.final:  # after every other stage: the replicates first
                self._run_replicates(log)
            key = self.stage_key(stage)
            self.keys[stage.name] = key
            if stage.final:
                self._run_final(stage, log)
            else:
                self._run_cached(stage, key, log)
            if self.until == stage.name:
                if self._stops_early(stage):  # `egoframe runs` reads this line: the run stopped short
                    log.info("stopping after stage %s (--until)", stage.name)
                if not stage.final:
                    self._run_replicates(log)
                break
        self._write_stages_json()
        return self.run_dir

    def _stops_early(self, stage: StageDef) -> bool:
        """Whether an enabled stage comes after ``stage`` (one whose ``enabled`` fails counts):
        ``--until`` it then leaves the run short of its end."""
        later = self.stages[[s.name for s in self.stages].index(stage.name) + 1 :]
        for s in later:
            try:
                if self._enabled(s):
                    return True
            except Exception:  # noqa: BLE001 - a broken stage beyond --until: the run does not reach it
                return True
        return False

    # ------------------------------------------------------------- replicates
    def _run_replicates(self, log: logging.Logger) -> None:
        """Replicates 1 … N−1 of the replicated stages that replicate 0 has run so far."""
        n = self.scenario.study.replicates
        if n <= 1 or self.replicate_keys:
            return
        todo = [s for s in self.stages if s.name in self.replicated() and s.name in self.keys]
        if not todo:
            return
        if self.scenario.study.parallel and self.scenario.study.share_dataset:
            self._run_replicates_parallel(todo, log)
            return
        for r in range(1, n):
            self.run_replicate(r, todo, log)

    def run_replicate(self, r: int, todo: Sequence[StageDef], log: logging.Logger) -> None:
        """Run (or reuse) replicate ``r`` of the stages ``todo``, in order."""
        keys = dict(self.keys)
        paths = dict(self.paths)
        self.replicate_timings[r] = {}
        for stage in todo:
            key = self.stage_key(stage, r, keys)
            keys[stage.name] = key
            paths[stage.name] = self._run_cached(
                stage, key, log, replicate=r, inputs={i: paths[i] for i in stage.inputs if i in paths},
                timings=self.replicate_timings[r], link=self.run_dir / "replicates" / f"r{r}" / stage.name,
            )
        self.replicate_keys[r] = {s.name: keys[s.name] for s in todo}
        self.replicate_paths[r] = {s.name: paths[s.name] for s in todo}

    def _run_replicates_parallel(self, todo: Sequence[StageDef], log: logging.Logger) -> None:
        from .interfaces.executor import Job

        n = self.scenario.study.replicates
        payload = {
            "data": self.scenario.raw, "source": self.scenario.source, "root": str(self.root), "run_id": self.run_id,
            "force": sorted(self.forced), "keys": self.keys, "paths": {k: str(v) for k, v in self.paths.items()},
            "todo": [s.name for s in todo],
        }
        jobs = [Job(run_replicate_job, (payload, r), key=f"replicate {r}") for r in range(1, n)]
        self.echo(f"[replicates] {n - 1} replicates of {', '.join(payload['todo'])} on the {self.scenario.executor.plugin} executor ...")
        executor = self.scenario.executor.build(self.registry)
        try:
            results = executor.map(jobs)
        finally:
            executor.close()
        for r, res in zip(range(1, n), results):
            self.replicate_keys[r] = res["keys"]
            self.replicate_paths[r] = {k: Path(v) for k, v in res["paths"].items()}
            self.replicate_timings[r] = res["timings"]
            for name, path in self.replicate_paths[r].items():
                self._link(path, self.run_dir / "replicates" / f"r{r}" / name)

    def _ctx(self, stage: StageDef, out: Path, log: logging.Logger, replicate: int = 0, inputs: dict[str, Path] | None = None,
             key: str | None = None) -> StageContext:
        inputs = self.paths if inputs is None else inputs
        study = self.scenario.study
        ctx = StageContext(
            scenario=self.scenario,
            registry=self.registry,
            out=out,
            inputs={i: inputs[i] for i in stage.inputs if i in inputs},
            seed=stage_seed(self.scenario.seed, stage.name, space=study.seed_space, replicate=replicate),
            log=log.getChild(stage.name if not replicate else f"{stage.name}.r{replicate}"),
            run_dir=self.run_dir,
            replicate=replicate,
            reads=stage.reads,
            stage=stage.name,
            key=key if key is not None else self.keys.get(stage.name),
        )
        ctx.config = stage_config(stage, ctx.scenario)
        return ctx

    def _enabled(self, stage: StageDef) -> bool:
        if stage.enabled is None:
            return True
        if stage.name not in self._enabled_memo:  # a stage's answer depends on the scenario alone
            self._enabled_memo[stage.name] = bool(stage_function(stage, self.registry, "enabled")(self.scenario))
        return self._enabled_memo[stage.name]

    def _run_cached(
        self, stage: StageDef, key: str, log: logging.Logger, *, replicate: int = 0, inputs: dict[str, Path] | None = None,
        timings: dict[str, dict[str, Any]] | None = None, link: Path | None = None,
    ) -> Path:
        timings = self.timings if timings is None else timings
        tag = stage.name if not replicate else f"{stage.name} r{replicate}"
        final = self.cache / f"{stage.name}-{key}"
        self._check_inside(final, self.cache)
        lock = FileLock(self.cache / f"{stage.name}-{key}.lock")

        def waiting(holder: str) -> None:
            self.echo(f"[{tag}] waiting for egoframe process {holder or '?'}, which is computing {final.name} ...")
            log.info("stage %s: waiting for process %s (lock %s)", tag, holder or "?", lock.path)

        try:
            lock.acquire(on_wait=waiting)
        except OSError as exc:
            if is_disk_full(exc):
                raise DiskFullError(self._disk_full_message(tag, 0)) from exc
            raise
        try:
            info = self._reusable(stage, final, tag, log)
            if info is not None:
                self.echo(f"[{tag}] reusing cached artifacts ({final.name}, made in {info.get('seconds', 0):.1f} s)")
                log.info("stage %s: cached %s", tag, final)
                timings[stage.name] = {"seconds": info.get("seconds", 0.0), "cached": True}
            else:
                seconds = self._compute(stage, key, final, tag, log, replicate, inputs)
                timings[stage.name] = {"seconds": seconds, "cached": False}
        finally:
            lock.release()
        if not replicate:
            self.paths[stage.name] = final
        self._link(final, link or self.run_dir / stage.name)
        return final

    def _reusable(self, stage: StageDef, final: Path, tag: str, log: logging.Logger, *, read_only: bool = False) -> dict[str, Any] | None:
        """The record of the cached folder ``final`` if it may be reused (verified against its
        checksums), None when the stage must run; an ArtifactError when the folder is corrupt.
        ``read_only``: verify only, never record checksums into the folder (the report's check)."""
        marker = final / MARKER
        if (stage.name in self.forced and not read_only) or not marker.is_file():
            return None
        fix = f"rerun with --force {stage.name}"
        try:
            info = read_marker(marker)
        except ArtifactError as exc:
            raise ArtifactError(f"cached artifact {final.name} of stage {tag}: {exc}; {fix}") from exc
        files = info.get("files")
        t0 = time.perf_counter()
        if not isinstance(files, dict) and read_only:
            log.info("stage %s: %s was made before checksums: nothing to verify it against", tag, final)
            return info
        if not isinstance(files, dict):  # made before checksums: adopt it (nothing to compare with)
            info["files"] = record_folder(final)
            info["checksum"] = "sha256"
            write_atomic(marker, json.dumps(info, indent=1))
            log.info("stage %s: recorded checksums of %s (made before checksums) in %.2f s", tag, final, time.perf_counter() - t0)
            return info
        problems, refreshed = verify_folder(final, files)
        if problems:
            shown = "; ".join(problems[:5]) + (f"; … and {len(problems) - 5} more" if len(problems) > 5 else "")
            log.error("stage %s: cached %s fails verification: %s", tag, final, shown)
            raise ArtifactError(f"cached artifact {final} (stage {tag}) is corrupt or incomplete: {shown}; {fix}")
        if refreshed and not read_only:
            write_atomic(marker, json.dumps(info, indent=1))
        log.info("stage %s: verified %d files of %s in %.2f s", tag, len(files), final.name, time.perf_counter() - t0)
        return info

    def _compute(
        self, stage: StageDef, key: str, final: Path, tag: str, log: logging.Logger, replicate: int, inputs: dict[str, Path] | None,
    ) -> float:
        """Run ``stage`` into a temporary folder, record its checksums and rename it to ``final``."""
        tmp = self.cache / f"{stage.name}-{key}.tmp-{os.getpid()}"
        self._check_inside(tmp, self.cache)
        ctx: StageContext | None = None
        try:
            if tmp.exists():
                shutil.rmtree(tmp)
            tmp.mkdir(parents=True)
            self.echo(f"[{tag}] {stage.doc} ...")
            log.info("stage %s: running into %s", tag, tmp)
            ctx = self._ctx(stage, tmp, log, replicate, inputs, key)
            t0 = time.perf_counter()
            stage_function(stage, self.registry)(ctx)
            ctx.close()  # the executor's workers are done before the folder is hashed and renamed
            seconds = time.perf_counter() - t0
            th = time.perf_counter()
            files = record_folder(tmp)
            write_atomic(
                tmp / MARKER,
                json.dumps({"stage": stage.name, "key": key, "replicate": replicate, "seconds": seconds, "version": __version__,
                            "inputs": {i: ctx.inputs[i].name for i in ctx.inputs}, "checksum": "sha256", "files": files}, indent=1),
            )
            log.info("stage %s: checksums of %d files (%.1f MB) in %.2f s", tag, len(files),
                     sum(f.get("size", 0) for f in files.values()) / 1e6, time.perf_counter() - th)
            self._replace(tmp, final)
        except BaseException as exc:
            if ctx is not None:
                try:
                    ctx.close()  # first: no worker may write into tmp after it is removed
                except Exception:  # noqa: BLE001 - the stage's own error is the one to report
                    log.exception("stage %s: closing its executor failed", tag)
            partial = folder_size(tmp)
            shutil.rmtree(tmp, ignore_errors=True)
            if isinstance(exc, Exception):
                log.exception("stage %s failed", tag)  # `egoframe runs` reads this line: the run failed
            else:
                log.warning("stage %s interrupted (%s)", tag, type(exc).__name__)
            if isinstance(exc, Exception) and is_disk_full(exc):
                raise DiskFullError(self._disk_full_message(tag, partial)) from exc
            raise
        self.echo(f"[{tag}] done in {seconds:.1f} s")
        log.info("stage %s: done in %.1f s", tag, seconds)
        return seconds

    def _replace(self, tmp: Path, final: Path) -> None:
        """Put the complete folder ``tmp`` at ``final``: an old ``final`` is renamed aside first
        (a rename onto a non-empty folder fails), then deleted."""
        old = None
        if final.exists() or final.is_symlink():
            old = final.with_name(f"{final.name}.old.tmp-{os.getpid()}")
            if old.is_symlink() or old.is_file():
                old.unlink()
            elif old.exists():
                shutil.rmtree(old)
            os.rename(final, old)
        try:
            os.rename(tmp, final)
        except BaseException:
            if old is not None and not final.exists():
                os.rename(old, final)
            raise
        if old is not None:
            if old.is_symlink():
                old.unlink()
            else:
                shutil.rmtree(old, ignore_errors=True)

    def _disk_full_message(self, tag: str, partial: int) -> str:
        try:
            free = shutil.disk_usage(self.cache if self.cache.exists() else self.root).free
        except OSError:
            free = 0
        where = self.cache.resolve() if self.cache.exists() else self.root
        need = (
            f"needs ≈ {max(partial / 1e6, 1):.0f} MB or more — it had written {partial / 1e6:.0f} MB when the disk filled"
            if partial else "needs a little more space"
        )
        return (
            f"disk full at {tag} ({need}; free {free / 1e6:.0f} MB on {where} now); free some space or use --out on a "
            "larger disk, then run the same command again (completed stages are cached)"
        )

    def _check_inside(self, path: Path, base: Path) -> None:
        """Refuse to write ``path`` unless it resolves inside ``base`` (the runs root or the cache)."""
        resolved = Path(path).resolve()
        root = Path(base).resolve()
        if not resolved.is_relative_to(root):
            raise EgoframeError(f"refusing to write {path}: it resolves to {resolved}, outside the runs root {root} (a symbolic link on the way?)")

    def _write(self, path: Path, text: str) -> None:
        self._check_inside(path.parent, self.root)
        if path.is_symlink():
            raise EgoframeError(f"refusing to write {path}: it is a symbolic link (egoframe writes run files itself)")
        write_atomic(path, text)

    def _link(self, target: Path, link: Path) -> None:
        """Make ``link`` a relative symbolic link to ``target``. Only a symbolic link into the cache
        (one egoframe made) is ever replaced; anything else in the way stops the run."""
        self._check_inside(link.parent, self.root)
        link.parent.mkdir(parents=True, exist_ok=True)
        self._check_inside(link.parent, self.root)
        rel = os.path.relpath(target, link.parent)
        if link.is_symlink():
            if os.readlink(link) == rel:
                return
            if not link.resolve().is_relative_to(self.cache.resolve()):
                raise EgoframeError(
                    f"{link} is a symbolic link to {os.readlink(link)}, not a stage link egoframe made; "
                    "egoframe leaves it alone: move it away (or choose another --run-id) and run again"
                )
        elif link.exists():
            kind = "folder" if link.is_dir() else "file"
            raise EgoframeError(
                f"{link} is a real {kind}, not a stage link egoframe made; egoframe never deletes it: "
                "move it away (or choose another --run-id) and run again"
            )
        tmp = link.with_name(f".{link.name}.link-{os.getpid()}")
        if tmp.is_symlink():
            tmp.unlink()
        os.symlink(rel, tmp)
        os.replace(tmp, link)  # atomic: the old link (if any) is swapped, never deleted first

    def _run_final(self, stage: StageDef, log: logging.Logger) -> None:
        """Run a final stage (the report) into the run folder: uncached, with every stage's timings
        and every replicate's stage folders (``ctx.replicates``)."""
        self.echo(f"[{stage.name}] {stage.doc} ...")
        ctx = self._ctx(stage, self.run_dir, log)
        ctx.replicates = tuple(
            {**{k: v for k, v in self.paths.items()}, **self.replicate_paths.get(r, {})} for r in range(1 + len(self.replicate_paths))
        )
        t0 = time.perf_counter()
        stage_function(stage, self.registry)(ctx, timings=self.timings)
        self.timings[stage.name] = {"seconds": time.perf_counter() - t0, "cached": False}

    _run_report = _run_final  # older name

    def report_only(self) -> Path:
        """Rerun the final stages (the report) of the run folder ``run_dir`` on the artifacts its
        stage links point to (and ``replicates/r<k>/``), with the timings of its ``stages.json``:
        nothing else is recomputed, and metrics.json comes out as the run wrote it. A link whose
        artifact is gone leaves that stage out (said through ``echo``). Returns the run folder."""
        run_dir = self.run_dir
        try:
            stages = json.loads((run_dir / "stages.json").read_text())
        except (OSError, ValueError):
            stages = {}
        if not isinstance(stages, dict):
            stages = {}
        if not stages:
            self.echo(f"[report] {run_dir / 'stages.json'} is missing (an interrupted run): the report has no stage timings")
        lock = FileLock(run_dir / RUN_LOCK)
        if not lock.acquire(wait=False):
            raise ConfigError(f"{run_dir} is in use by another egoframe process (pid {lock.holder() or '?'}); wait for it to finish")
        try:
            log = self._logger()
            upstream = [s.name for s in self.stages if not s.final]
            for name in upstream:
                link = run_dir / name
                if link.is_dir():
                    self._verified(self.stage(name), link.resolve(), log)
                    self.paths[name] = link.resolve()
                elif link.is_symlink():
                    self.echo(f"[report] {link} points to {os.readlink(link)}, which is gone: the report leaves stage {name} out")
                entry = stages.get(name)
                if isinstance(entry, dict) and name in self.paths:
                    self.timings[name] = {k: entry[k] for k in ("seconds", "cached") if k in entry}
            k = 1
            while (run_dir / "replicates" / f"r{k}").is_dir():
                rep = run_dir / "replicates" / f"r{k}"
                self.replicate_paths[k] = {p.name: self._verified(self.stage(p.name), p.resolve(), log, k)
                                           for p in sorted(rep.iterdir()) if p.name in upstream and p.is_dir()}
                k += 1
            for stage in self.stages:
                if stage.final and self._enabled(stage):
                    self._run_final(stage, log)
        finally:
            lock.release()
        return run_dir

    def _verified(self, stage: StageDef, folder: Path, log: logging.Logger, replicate: int = 0) -> Path:
        """``folder`` (a stage link's artifact) once it matches its recorded checksums (nothing is
        written into it); an ArtifactError naming it and the fix when it is corrupt or unfinished."""
        tag = stage.name if not replicate else f"{stage.name} r{replicate}"
        if self._reusable(stage, folder, tag, log, read_only=True) is None:
            raise ArtifactError(f"{folder} (stage {tag}) was never finished (no {MARKER}); rerun the scenario "
                                f"with --force {stage.name}, then remake the report")
        return folder

    def _write_stages_json(self) -> None:
        data = {
            name: {"key": self.keys.get(name), "path": str(self.paths.get(name, "")), **self.timings.get(name, {})}
            for name in self.stage_names
            if name in self.keys
        }
        data["resources"] = _resources(time.perf_counter() - getattr(self, "_t0", time.perf_counter()))
        if self.replicate_keys:
            data["replicates"] = {
                str(r): {n: {"key": k, "path": str(self.replicate_paths[r][n]), **self.replicate_timings.get(r, {}).get(n, {})} for n, k in keys.items()}
                for r, keys in sorted(self.replicate_keys.items())
            }
        self._write(self.run_dir / "stages.json", json.dumps(data, indent=1))

    def _expected_links(self) -> dict[str, str | None]:
        """Run-folder path of every stage link this configuration makes → the cache folder's name
        (``<stage>-<key>``): the enabled stages and, for a study, their replicates. Beyond
        ``--until`` a stage whose ``enabled`` fails (its plugin broken) maps to None: this run
        does not reach it, so its link is left alone."""
        keys: dict[str, str] = {}
        unknown: list[str] = []
        beyond = False
        for stage in self.stages:
            if stage.final:
                continue
            try:
                enabled = self._enabled(stage)
            except Exception:  # noqa: BLE001 - judged only when this run reaches the stage
                if not beyond:
                    raise
                unknown.append(stage.name)
                continue
            if enabled:
                keys[stage.name] = self.stage_key(stage, keys=keys)
            beyond = beyond or self.until == stage.name
        out: dict[str, str | None] = {name: f"{name}-{key}" for name, key in keys.items()}
        out.update({name: None for name in unknown})
        replicated = [s for s in self.stages if s.name in self.replicated() and s.name in keys]
        for r in range(1, self.scenario.study.replicates):
            rep = dict(keys)
            for stage in replicated:
                rep[stage.name] = self.stage_key(stage, r, rep)
                out[f"replicates/r{r}/{stage.name}"] = f"{stage.name}-{rep[stage.name]}"
        return out

    def _drop_stale(self, text: str) -> list[str]:
        """Make the run folder hold one configuration before this run adds to it (a re-run with
        other settings into the same run id), so that a run stopping early (a failure, ``--until``)
        never leaves a folder mixing two. Only what egoframe made goes, never a cached artifact:

        * the stage links (and those of ``replicates/r<k>``) that this configuration would not
          make, with the plots and videos the report copied from them;
        * when a link goes or the folder's scenario.yaml differs from ``text``, the report's own
          files: stages.json, metrics.json, study.md, report.md/html and its figures.

        The files go first and the links last, so that an interrupted drop is found again.
        Returns what went."""
        reps = self.run_dir / "replicates"
        old = self.run_dir / "scenario.yaml"
        changed = old.is_file() and not old.is_symlink() and _read_text(old) != text
        links = [(self.run_dir / n, n, n) for n in self.stage_names]
        if reps.is_dir() and not reps.is_symlink():
            links += [(rep / n, f"replicates/{rep.name}/{n}", n) for rep in sorted(reps.iterdir())
                      if re.fullmatch(r"r\d+", rep.name) and rep.is_dir() and not rep.is_symlink() for n in self.stage_names]
        present = [x for x in links if x[0].is_symlink()]
        if not present and not changed:
            return []  # a new run folder, or one with nothing to drop
        from .stages.report import OWN_PLOTS, report_copies

        expected = self._expected_links()
        cache = self.cache.resolve()
        plots = self.run_dir / "plots"
        stale, files = [], []
        for link, rel, stage in present:
            try:
                target = link.resolve()
            except (OSError, RuntimeError):  # a loop: not a link egoframe made
                continue
            if not target.is_relative_to(cache) or (rel in expected and expected[rel] in (None, Path(os.readlink(link)).name)):
                continue
            stale.append((link, rel))
            if rel != stage:
                continue
            if target.is_dir():  # what the report copied from it into the run folder
                pngs, vids = report_copies(stage, target)
                files += [plots / name for _, name in pngs] + [self.run_dir / name for _, name in vids]
            elif plots.is_dir():  # its artifact is gone: its copies carry its name
                files += list(plots.glob(f"{stage}_*.png"))
        if not stale and not changed:
            return []

        files += [self.run_dir / n for n in ("stages.json", "metrics.json", "study.md", "report.md", "report.html")]
        files += [plots / n for n in OWN_PLOTS.values()]
        dropped = []
        for p in files:
            if p.parent == plots and plots.is_symlink():  # never into a linked plots folder
                continue
            if p.is_file() and not p.is_symlink():
                p.unlink()
                dropped.append(str(p.relative_to(self.run_dir)))
        emptied = set()
        for link, rel in stale:
            link.unlink()
            dropped.append(rel)
            if link.parent != self.run_dir:
                emptied.add(link.parent)
        for rep in sorted(emptied):  # only the replicate folders this drop emptied
            if not any(rep.iterdir()):
                rep.rmdir()
        if emptied and reps.is_dir() and not any(reps.iterdir()):
            reps.rmdir()
        return dropped

    def _clean_stale_tmp(self) -> None:
        for p in self.cache.glob("*.tmp-*"):
            try:
                pid = int(p.name.rsplit("-", 1)[1])
            except ValueError:
                continue
            if not pid_alive(pid):
                shutil.rmtree(p, ignore_errors=True)

    def _logger(self) -> logging.Logger:
        log = logging.getLogger(f"egoframe.run.{self.scenario.name}.{self.run_id}")
        log.setLevel(logging.INFO)
        log.propagate = False
        path = os.path.abspath(self.run_dir / "run.log")
        for old in list(log.handlers):  # the same scenario and run id under another runs root, earlier in this process
            if getattr(old, "baseFilename", None) != path:
                log.removeHandler(old)
                old.close()
        if not log.handlers:
            self._check_inside(self.run_dir / "run.log", self.root)
            handler = logging.FileHandler(self.run_dir / "run.log")
            handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
            log.addHandler(handler)
        return log


def _resources(wall_s: float) -> dict[str, float]:
    """This command's wall time and the peak resident memory of this process and of its
    finished worker processes (MiB; Linux reports ru_maxrss in KiB)."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return {"wall_s": round(wall_s, 1), "peak_rss_mib": round(own, 1), "peak_rss_workers_mib": round(children, 1)}


def run_replicate_job(payload: dict[str, Any], r: int) -> dict[str, Any]:
    """Executor job: replicate ``r`` of a study's replicated stages (see ``Pipeline._run_replicates``)."""
    from .scenario import build_scenario

    scn = build_scenario(payload["data"], source=payload["source"])
    pipe = Pipeline(scn, runs_root=Path(payload["root"]), run_id=payload["run_id"])
    pipe.forced = set(payload["force"])
    pipe.keys = dict(payload["keys"])
    pipe.paths = {k: Path(v) for k, v in payload["paths"].items()}
    log = pipe._logger()
    todo = [s for s in pipe.stages if s.name in payload["todo"]]
    with _cache_env(pipe.cache):
        pipe.run_replicate(r, todo, log)
    return {
        "keys": pipe.replicate_keys[r],
        "paths": {k: str(v) for k, v in pipe.replicate_paths[r].items()},
        "timings": pipe.replicate_timings[r],
    }


_ENV_LOCK = threading.Lock()
_ENV_STATE: dict[str, Any] = {"depth": 0, "previous": None}


@contextlib.contextmanager
def _cache_env(cache: Path):
    """``$EGOFRAME_CACHE_DIR`` = ``cache`` (absolute) while a run is in progress; the value from
    before the first of overlapping runs (threads of one process) is put back after the last."""
    with _ENV_LOCK:
        if _ENV_STATE["depth"] == 0:
            _ENV_STATE["previous"] = os.environ.get(CACHE_ENV)
        _ENV_STATE["depth"] += 1
        os.environ[CACHE_ENV] = str(Path(cache).resolve())
    try:
        yield
    finally:
        with _ENV_LOCK:
            _ENV_STATE["depth"] -= 1
            if _ENV_STATE["depth"] == 0:
                previous = _ENV_STATE["previous"]
                if previous is None:
                    os.environ.pop(CACHE_ENV, None)
                else:
                    os.environ[CACHE_ENV] = previous


_UMASK = os.umask(0)  # read once, at import (setting it back at once): mkstemp's files get the usual mode
os.umask(_UMASK)


def _read_text(path: Path) -> str | None:
    try:
        return path.read_text()
    except (OSError, UnicodeDecodeError):
        return None


def fresh_tmp(path: Path, suffix: str = "") -> Path:
    """A new, empty temporary file beside ``path`` (created exclusively: a name nobody else can
    hold or have planted a link at), to be written and then renamed over ``path``. Its name ends
    in ``.tmp-<pid><suffix>``."""
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f"{path.name}.", suffix=f".tmp-{os.getpid()}{suffix}")
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp makes it private: the file gets the mode any new file would
    finally:
        os.close(fd)
    return Path(name)


def replace_atomic(path: Path, write: Callable[[Path], Any], suffix: str = "") -> None:
    """Make ``path`` by ``write(tmp)`` into a fresh temporary file (:func:`fresh_tmp`) renamed over
    it: a symbolic link at ``path`` is replaced, never written through, and a failed write leaves
    nothing behind."""
    tmp = fresh_tmp(path, suffix)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed over it (removed on failure)."""
    replace_atomic(path, lambda tmp: tmp.write_text(text))


def copy_atomic(src: Path, dst: Path) -> None:
    """Copy ``src`` to ``dst`` through a temporary file renamed over it (:func:`replace_atomic`)."""
    replace_atomic(dst, lambda tmp: shutil.copyfile(src, tmp))


def run_stage(
    scenario: Scenario,
    stage: str | StageDef,
    out: Path | str,
    *,
    inputs: dict[str, Path | str] | None = None,
    registry: Registry | None = None,
    seed: int | None = None,
    replicate: int = 0,
    log: logging.Logger | None = None,
    run_dir: Path | str | None = None,
) -> Any:
    """Run one stage of ``scenario`` into the folder ``out`` (made if missing; no cache, no run
    folder, no lock) and return what its function returns — for benchmarks and experiments that
    want one stage's output where they choose.

    ``stage``: a stage name of ``registry`` (default: the installed plugins') or a StageDef.
    ``inputs``: the upstream stages' folders by stage name (only the stage's own inputs are
    accepted). The context is the pipeline's: ``ctx.scenario`` shows the stage's declared reads,
    the seed is the pipeline's stage seed (``seed`` replaces it), ``ctx.config`` the stage's
    settings; the scenario's executor is closed when the stage returns. A final stage (the
    report) is called with ``timings={}`` and writes into ``run_dir`` (default: ``out``)."""
    registry = registry or default_registry()
    if isinstance(stage, StageDef):
        sd = stage
    else:
        table = stage_table(registry)
        check_stage_name(stage, "run_stage", [s.name for s in table])
        sd = next(s for s in table if s.name == stage)
    given = {str(k): Path(v) for k, v in (inputs or {}).items()}
    extra = sorted(set(given) - set(sd.inputs))
    if extra:
        raise ConfigError(f"{sd.who()} takes no input {', '.join(map(repr, extra))} (its inputs: {', '.join(sd.inputs) or 'none'})")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    study = scenario.study
    ctx = StageContext(
        scenario=scenario,
        registry=registry,
        out=out,
        inputs=given,
        seed=stage_seed(scenario.seed, sd.name, space=study.seed_space, replicate=replicate) if seed is None else int(seed),
        log=log or logging.getLogger(f"egoframe.stage.{sd.name}"),
        run_dir=Path(run_dir) if run_dir is not None else (out if sd.final else None),
        replicate=replicate,
        reads=sd.reads,
        stage=sd.name,
    )
    ctx.config = stage_config(sd, ctx.scenario)
    fn = stage_function(sd, registry)
    try:
        return fn(ctx, timings={}) if sd.final else fn(ctx)
    finally:
        ctx.close()


__all__ = [
    "FILE_FIELDS", "Pipeline", "StageDef", "check_run_id", "check_stage_name", "run_stage", "stage_names", "stage_table", "write_atomic",
]
