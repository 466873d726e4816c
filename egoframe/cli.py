"""The ``egoframe`` command line.

Every user mistake (bad scenario, unknown plugin, missing file) exits with status 2 and one
clear message; no traceback. Start-up imports neither torch nor dartpy.

A reader that closes the pipe early (``egoframe plugins | head``) ends the command quietly:
no ``BrokenPipeError`` traceback, exit status 141 (128 + SIGPIPE, what a shell reports for a
writer killed by a closed pipe). A third-party plugin that hangs or ends the process at
import cannot stall or kill a command (see :mod:`egoframe.registry`).
"""

from __future__ import annotations

import argparse
import os
import sys
import textwrap
from pathlib import Path

from . import __version__
from .errors import EgoframeError

EPILOG = """\
examples:
  egoframe run scenarios/forward_grass.yaml          the main job (about 30 min on 2 cores)
  egoframe run scenarios/smoke.yaml --set stages.collect.episodes=4
  egoframe validate scenarios/*.yaml                 check scenarios without running them
  egoframe plugins --kind texture                    what is installed
  egoframe describe simulator dart                   a plugin's configuration fields
  egoframe render scenarios/forward_grass.yaml --steps 40 --out /tmp/view
  egoframe compare runs/forward_grass/a runs/forward_grass/b   paired tables of two runs
  egoframe runs                                      past runs: status, wall time, headline figures
  egoframe report runs/forward_grass/a               remake a run's report.md / report.html / metrics.json
  egoframe bench --quick                             this machine's speed: steps/s per core, frames/s, samples/s, ms per plan

environment:
  EGOFRAME_STRICT_PLUGINS=1           a plugin that fails to load is an error
  EGOFRAME_DISABLE_PLUGIN_AUTOLOAD=1  load only the built-in plugins
  EGOFRAME_PLUGIN_TIMEOUT=SECONDS     time a third-party plugin may take to import in its check
                                      subprocess (default 10; 0: import in-process, unchecked)
  EGOFRAME_PROGRESS=1|0               force progress bars on or off
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="egoframe",
        description="egoframe: a legged robot learns a model of its own motion from an egocentric camera "
        "and uses it to walk, turn and adapt to damage. Runs are assembled from YAML scenarios.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"egoframe {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    r = sub.add_parser(
        "run",
        help="run a scenario's pipeline (gait → collect → train → evaluate → control → odometry → adapt → report)",
        description="Run every stage of a scenario. Artifacts are cached by a hash of the configuration "
        "that made them: a second run reuses them, an interrupted run resumes at the first missing stage.",
    )
    r.add_argument("scenario", help="scenario YAML file")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE", help="override a scenario key (repeatable)")
    r.add_argument("--out", default="runs", metavar="DIR", help="runs root folder (default: ./runs)")
    r.add_argument("--run-id", default=None, help="name of the run folder: letters, digits, - _ . (default: a timestamp)")
    r.add_argument("--force", action="append", default=[], metavar="STAGE", help="recompute STAGE and every stage after it (repeatable)")
    r.add_argument("--until", default=None, metavar="STAGE", help="stop after STAGE")

    v = sub.add_parser("validate", help="check scenario files without running them", description="Load and validate scenarios; print every problem found.")
    v.add_argument("scenarios", nargs="+", help="scenario YAML files")
    v.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE")

    pl = sub.add_parser("plugins", help="list installed plugins and components", description="List every component with its kind, plugin, distribution, version and status.")
    pl.add_argument("--kind", default=None, help="only this kind (simulator, texture, randomizer, gait, self_model, planner, task, executor, "
                    "or stage: the pipeline stages, in the order a run takes them)")

    d = sub.add_parser("describe", help="show a plugin's configuration fields", description="Show a component's configuration fields with types, defaults and help.")
    d.add_argument("kind", help="component kind, e.g. texture")
    d.add_argument("name", help="component name, e.g. grass")

    rd = sub.add_parser("render", help="write an egocentric video and a frame strip of a scenario's world", description="Walk the scenario's robot with its gait (default parameters, or --gait FILE) and write what its camera sees: view.mp4 and strip.png per texture.")
    rd.add_argument("scenario")
    rd.add_argument("--steps", type=int, default=40, help="control steps (default 40)")
    rd.add_argument("--out", required=True, metavar="DIR", help="output folder")
    rd.add_argument("--gait", default=None, metavar="FILE", help="gait.json from a run (default: the gait plugin's initial parameters)")
    rd.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE")
    c = sub.add_parser(
        "compare", help="paired comparison of runs that share their test rows and episode seeds",
        description="Compare the same-named self-models (prediction on the same test rows) and controllers (scores on the "
        "same episode seeds) of two or more finished runs, replicate by replicate: the difference, its bootstrap interval and "
        "a verdict (better / worse / no detectable difference; 'too few pairs' with one pair, 'not comparable' for NaN). "
        "Runs that do not share their rows or seeds are refused.",
    )
    c.add_argument("runs", nargs="+", metavar="RUN", help="run folders, e.g. runs/forward_grass/<run-id>")
    c.add_argument("--terrain", default="all", help="terrain of the prediction table (a texture name, heldout_texture or all)")
    c.add_argument("--bootstrap", type=int, default=2000, metavar="N", help="bootstrap resamples (default 2000)")
    c.add_argument("--level", type=float, default=0.95, help="confidence level (default 0.95)")
    rs = sub.add_parser(
        "runs", help="list past runs: scenario, run id, seed, date, wall time, headline figures, status",
        description="List the run folders under a runs root (<root>/<scenario>/<run-id>/): scenario, run id, seed, when the "
        "last attempt started, its wall time, the best model's R² of dy and the best controller's score, and the status: "
        "complete, budget-limited (a training stopped on a wall-clock cap), stopped (at --until), failed (a stage raised an "
        "error), interrupted (no stages.json or report) or running.",
    )
    rs.add_argument("root", nargs="?", default="runs", metavar="DIR", help="runs root folder (default: ./runs)")
    rp = sub.add_parser(
        "report", help="regenerate a run's report.md, report.html and metrics.json from its artifacts",
        description="Rerun the report stage of a run folder on the artifacts its stage links point to (and replicates/): "
        "nothing is recomputed; metrics.json comes out as the run wrote it.",
    )
    rp.add_argument("run", metavar="RUN", help="run folder, e.g. runs/forward_grass/<run-id>")
    b = sub.add_parser(
        "bench", help="measure this machine on one core: physics and control steps, camera frames, collection, training, planning",
        description="Run a fixed small benchmark suite on one core (one torch and one OpenCV thread, collection with one "
        "worker) and print each figure per CPU-second (what one core delivers, whatever else runs) and per wall second, "
        "with the machine, its load at the start and end, and the versions: DART sub-steps (the physics limit), full control "
        "steps with camera and IMU, camera frames, collection samples, training samples of the cnn and an MLP, and ms per MPC "
        "plan with the cnn. Figures, never a pass/fail: see docs/core.md, 'Benchmarks and experiments'.",
    )
    b.add_argument("--quick", action="store_true", help="smaller sizes (well under a minute on 2 cores; the default takes a few minutes)")
    b.add_argument("--only", nargs="+", action="extend", default=None, metavar="NAME",
                   help="run only these: physics, control, camera, collect, train, plan")
    b.add_argument("--json", default=None, metavar="FILE", help="also write the figures, machine, load and versions to FILE as JSON")
    return p


#: exit status after the reader of stdout went away (128 + SIGPIPE)
EXIT_BROKEN_PIPE = 141


def main(argv: list[str] | None = None) -> int:
    """Run one command; its exit status (0 ok, 2 user error, 130 interrupted, 141 closed pipe).

    Output is flushed before returning, so that a closed stdout is noticed here: stdout is
    then pointed at /dev/null (as the Python documentation on SIGPIPE recommends, so that the
    interpreter's final flush stays quiet too) and the status is :data:`EXIT_BROKEN_PIPE`.
    """
    try:
        try:
            return _main(argv)
        finally:  # also after argparse's --help / --version (SystemExit)
            sys.stdout.flush()
    except BrokenPipeError:
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):  # stdout without a file descriptor (a test's capture)
            pass
        return EXIT_BROKEN_PIPE


def _main(argv: list[str] | None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return _dispatch(args)
    except EgoframeError as exc:
        print(f"egoframe: error: {exc}", file=sys.stderr)
        return 2
    except (NotADirectoryError, IsADirectoryError, FileExistsError, PermissionError) as exc:
        # a path of the wrong kind in the way (a file where a folder belongs, or the reverse), or no
        # permission, inside a folder the user gave: a user's matter. Anywhere else it is a bug: raise.
        where = _user_path(exc, args)
        if where is None:
            raise
        hint = ("it lies in egoframe's cache: rerun with --force <stage> for the stage it belongs to"
                if ".cache" in Path(where).parts else "check the folders given (--out, the run folder) and what lies in them")
        print(f"egoframe: error: {where}: {exc.strerror or exc}; {hint}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\negoframe: interrupted; completed stages are cached — run the same command again to resume", file=sys.stderr)
        return 130


def _user_path(exc: OSError, args: argparse.Namespace) -> str | None:
    """The path ``exc`` is about (the target of a rename first) when it lies in a folder given on
    the command line (--out, a run folder, a runs root); None otherwise."""
    given = []
    for name in ("out", "run", "root", "runs"):
        value = getattr(args, name, None)
        given += value if isinstance(value, list) else [value]
    given = [Path(g).resolve() for g in given if isinstance(g, str) and g]
    for p in (exc.filename2, exc.filename):
        if p is None:
            continue
        resolved = Path(os.fsdecode(p)).resolve()
        if any(resolved.is_relative_to(g) for g in given):
            return os.fsdecode(p)
    return None


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "plugins":
        return _cmd_plugins(args)
    if args.command == "describe":
        return _cmd_describe(args)
    if args.command == "validate":
        return _cmd_validate(args)
    if args.command == "run":
        return _cmd_run(args)
    if args.command == "render":
        return _cmd_render(args)
    if args.command == "compare":
        return _cmd_compare(args)
    if args.command == "runs":
        return _cmd_runs(args)
    if args.command == "report":
        return _cmd_report(args)
    if args.command == "bench":
        return _cmd_bench(args)
    raise AssertionError(args.command)


def _cmd_plugins(args) -> int:
    from .interfaces import KINDS
    from .registry import default_registry, unknown_message

    reg = default_registry()
    if args.kind is not None and args.kind not in (*KINDS, "stage"):
        raise EgoframeError(unknown_message("kind", args.kind, (*KINDS, "stage")))
    rows = [("KIND", "NAME", "PLUGIN", "DISTRIBUTION", "VERSION", "STATUS")]
    if args.kind != "stage":
        for c in reg.components(args.kind):
            rows.append((c.kind, c.name, c.plugin, c.distribution, c.version, f"broken: {c.problem}" if c.problem else "ok"))
        for (kind, name), comps in sorted(reg.conflicts().items()):
            if args.kind in (None, kind):
                who = " / ".join(c.distribution for c in comps)
                rows.append((kind, name, ",".join(c.plugin for c in comps), who, "-", "conflict: claimed by " + who))
    if args.kind in (None, "stage"):
        rows += _stage_rows(reg)
    widths = [max(len(str(r[i])) for r in rows) for i in range(5)]
    for r in rows:
        print("  ".join(str(x).ljust(w) for x, w in zip(r[:5], widths, strict=True)) + "  " + r[5])
    broken = [p for p in reg.plugins if p.status != "ok"]
    if broken:
        print("\nbroken plugins (not loaded; the others work):")
        for p in broken:
            print(f"  {p.plugin} ({p.distribution} {p.version}): broken: {p.error}")
    unusable = [c for c in reg.components(args.kind) if c.problem] if args.kind != "stage" else []
    if unusable:
        print("\nbroken components (a scenario that uses one is refused; the rest of their plugin works):")
        for c in unusable:
            print(f"  {c.broken_message()}")
    return 0


def _stage_rows(reg) -> list[tuple[str, ...]]:
    """``egoframe plugins`` rows of the pipeline stages: in run order, or (when the stages cannot
    be ordered: a conflict, an unknown input, a cycle) as registered, with the problem."""
    from .errors import ConfigError
    from .pipeline import stage_table

    try:
        stages, problem = stage_table(reg), ""
    except ConfigError as exc:
        stages, problem = reg.stages(), str(exc)
    rows = [("stage", s.name, s.plugin, s.distribution, s.version, "ok" if not problem else "not run: see below") for s in stages]
    for name, claims in sorted(reg.stage_conflicts().items()):
        who = " / ".join(s.distribution for s in claims)
        rows.append(("stage", name, ",".join(s.plugin for s in claims), who, "-", "conflict: claimed by " + who))
    if problem:
        rows.append(("stage", "-", "-", "-", "-", "the pipeline refuses to run: " + problem))
    return rows


def _cmd_describe(args) -> int:
    from .config import describe_fields
    from .registry import default_registry

    reg = default_registry()
    comp = reg.verify(args.kind, args.name)  # a broken component: one line naming it, its plugin and what to do
    print(f"{comp.kind} '{comp.name}' — from plugin '{comp.plugin}' ({comp.distribution} {comp.version})")
    if comp.description:
        print(textwrap.fill(comp.description, width=96, initial_indent="  ", subsequent_indent="  "))
    try:
        cls = comp.config_class()
    except Exception as exc:  # noqa: BLE001
        raise EgoframeError(f"{args.kind} '{args.name}': its configuration class cannot be imported: {exc}") from None
    if cls is None:
        print("\n  (no configuration)")
        return 0
    print(f"\nconfiguration ({cls.__module__}.{cls.__qualname__}); use in a scenario as {{plugin: {comp.name}, KEY: VALUE, ...}}\n")
    for f in describe_fields(cls):
        cons = f"  [{f['constraints']}]" if f["constraints"] else ""
        print(f"  {f['name']}: {f['type']} = {f['default']}{cons}")
        if f["help"]:
            print(textwrap.fill(f["help"], width=96, initial_indent="      ", subsequent_indent="      "))
    return 0


def _cmd_validate(args) -> int:
    from .errors import ConfigError
    from .pipeline import stage_table
    from .registry import default_registry
    from .scenario import load_scenario

    try:  # what `run` checks before any stage: the registered stages form a pipeline
        stage_table(default_registry())
        refused = ""
    except EgoframeError as exc:
        refused = str(exc)
    failures = 0
    for path in args.scenarios:
        try:
            scn = load_scenario(path, args.overrides)
        except ConfigError as exc:
            failures += 1
            print(f"egoframe: error: {exc}", file=sys.stderr)
            continue
        if refused:
            failures += 1
            print(f"egoframe: error: {path}: the pipeline refuses to run it: {refused}", file=sys.stderr)
            continue
        print(f"{path}: ok (scenario '{scn.name}': {len(scn.textures)} textures, {len(scn.models)} models, {len(scn.tasks)} tasks)")
    return 2 if failures else 0


def _cmd_run(args) -> int:
    from .pipeline import Pipeline, check_run_id, check_stage_name
    from .scenario import load_scenario

    if args.run_id is not None:
        check_run_id(args.run_id)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise EgoframeError(f"--out {args.out}: is a file, not a folder")
    for f in args.force:
        check_stage_name(f, "--force")
    if args.until:
        check_stage_name(args.until, "--until")
    scn = load_scenario(args.scenario, args.overrides)
    pipe = Pipeline(scn, runs_root=Path(args.out), run_id=args.run_id, force=args.force, until=args.until, echo=lambda m: print(m, flush=True))
    run_dir = pipe.run()
    print(f"run folder: {run_dir}")
    for name in ("report.md", "metrics.json"):
        if (run_dir / name).exists():
            print(f"  {run_dir / name}")
    return 0


def _cmd_compare(args) -> int:
    from .comparisons import compare_runs

    if not 100 <= args.bootstrap <= 100000:
        raise EgoframeError("--bootstrap must be between 100 and 100000")
    if not 0.5 < args.level < 1:
        raise EgoframeError("--level must be between 0.5 and 1 (e.g. 0.95)")
    for run in args.runs:
        if not Path(run).is_dir():
            raise EgoframeError(f"{run}: no such run folder")
    print(compare_runs([Path(r) for r in args.runs], n_boot=args.bootstrap, level=args.level, terrain=args.terrain), end="")
    return 0


def _cmd_runs(args) -> int:
    from .runs import find_runs, runs_table

    runs = find_runs(Path(args.root))
    if not runs:
        print(f"no runs under {args.root}")
        return 0
    print(runs_table(runs), end="")
    return 0


def _cmd_report(args) -> int:
    from .runs import regenerate_report

    run = Path(args.run)
    if not run.is_dir():
        raise EgoframeError(f"{args.run}: no such run folder")
    run_dir = regenerate_report(run, echo=lambda m: print(m, flush=True))
    for name in ("report.md", "report.html", "metrics.json"):
        if (run_dir / name).exists():
            print(f"  {run_dir / name}")
    return 0


def _cmd_bench(args) -> int:
    from . import bench

    try:
        items = bench.check_items(args.only)
    except ValueError as exc:
        raise EgoframeError(f"--only: {exc}") from None
    if args.json is not None:
        parent = Path(args.json).parent
        if Path(args.json).is_dir() or not parent.is_dir():
            raise EgoframeError(f"--json {args.json}: " + ("is a folder" if Path(args.json).is_dir() else f"no folder {parent}"))
    bench.one_core()
    facts = bench.machine_facts()
    for line in bench.header_lines(facts, args.quick, items):
        print(line, flush=True)
    report = bench.run_suite(quick=args.quick, only=items, echo=lambda m: print(m, flush=True), facts=facts)
    print(bench.footer_line(report))
    if args.json is not None:
        try:
            Path(args.json).write_text(bench.report_json(report))
        except OSError as exc:
            raise EgoframeError(f"--json {args.json}: cannot write: {exc.strerror or exc}") from None
        print(f"  {args.json}")
    return 0


def _cmd_render(args) -> int:
    from .render import render_scenario
    from .scenario import load_scenario

    from .stages.configs import MAX_STEPS

    if not 1 <= args.steps <= MAX_STEPS:
        raise EgoframeError(f"--steps must be between 1 and {MAX_STEPS} (one episode's control steps), got {args.steps}")
    scn = load_scenario(args.scenario, args.overrides)
    written = render_scenario(scn, steps=args.steps, out=Path(args.out), gait_file=Path(args.gait) if args.gait else None)
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":  # pragma: no cover
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
