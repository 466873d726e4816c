"""Write the study's tables into README.md and docs/results.md from a finished study run.

    python experiments/study_tables.py runs/study_forward_grass/<run-id> [--main runs/forward_grass/<run-id>]

Every figure comes from the run folders' metrics.json, study.md and stages.json; the blocks
between ``<!-- study:begin -->`` and ``<!-- study:end -->`` (README.md) and
``<!-- study-full:begin -->`` … ``<!-- study-full:end -->`` (docs/results.md) are replaced,
nothing else is touched. The blocks name the command and the runs that made them.
"""

from __future__ import annotations

import argparse
import shlex
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from egoframe.comparisons import HEADLINE_MODELS, OUTPUTS  # noqa: E402
from egoframe.stats import flat_comparison, span  # noqa: E402


def _load(run: Path) -> tuple[dict, dict]:
    metrics = json.loads((run / "metrics.json").read_text())
    stages = json.loads((run / "stages.json").read_text()) if (run / "stages.json").is_file() else {}
    return metrics, stages


def _ci(m: dict, key: str, fmt: str = "{:.3f}") -> str:
    return f"{fmt.format(m[key + '.mean'])} [{fmt.format(m[key + '.lo'])}, {fmt.format(m[key + '.hi'])}]"


def _cmp(m: dict, group: str, a: str, b: str, tail: str, fmt: str = "{:+.3f}") -> str:
    """A comparison cell, stated as a vs b whichever order the run stored it in."""
    c = flat_comparison(m, f"compare.{group}", a, b, tail)
    if c is None:
        return "—"
    word = f"**{c['verdict']}**" if c["verdict"] in ("better", "worse") else c["verdict"]
    return f"{span(c['diff'] + 0.0, c['lo'] + 0.0, c['hi'] + 0.0, fmt)} {word}"  # + 0.0: no "-0.00"


def _minutes(s: float) -> str:
    return f"{int(s // 60)} min {int(round(s % 60))} s"


def _stage_seconds(stages: dict) -> float:
    total = sum(v.get("seconds", 0.0) for k, v in stages.items() if isinstance(v, dict) and "key" in v and not v.get("cached"))
    for rep in stages.get("replicates", {}).values():
        total += sum(v.get("seconds", 0.0) for v in rep.values() if not v.get("cached"))
    return total


def readme_block(run: Path, m: dict, stages: dict, main: tuple[Path, dict, dict] | None, cmd: str) -> str:
    R = m["study.replicates"]
    import yaml

    scn = yaml.safe_load((run / "scenario.yaml").read_text())
    order = list(scn["models"])  # the scenario's order
    models = [k for k in order if f"study.prediction.all.{k}.r2.dy.mean" in m]
    lines = [
        f"From `{cmd}` — run `{run.name}` of scenario `{scn['name']}`: {R} replicates (own training seeds and "
        f"fresh control episodes each), seed space **{m['study.seed_space']}**, budget-limited: {'yes' if m['budget_limited'] else 'no'}. "
        "Brackets: 95 % bootstrap interval (test rows and replicates resampled for prediction, episodes within replicates "
        "and replicates for control); a verdict is better/worse only when the interval excludes zero.",
        "",
        "**Prediction** (held-out test episodes, all terrains; R² mean over replicates):",
        "",
        "| model | dx | dy | dyaw |",
        "|---|---|---|---|",
    ]
    for k in models:
        lines.append(f"| {k} | " + " | ".join(_ci(m, f"study.prediction.all.{k}.r2.{o}") for o in OUTPUTS) + " |")
    lines += ["", "**Is vision worth anything?** R² difference A − B:", "", "| A vs B | question | dx | dy | dyaw |", "|---|---|---|---|---|"]
    words = []
    for a, b, q in HEADLINE_MODELS:
        if a in models and b in models:
            cells = [_cmp(m, "prediction.all", a, b, f".r2.{o}") for o in OUTPUTS]
            lines.append(f"| {a} vs {b} | {q} | " + " | ".join(cells) + " |")
            by: dict[str, list[str]] = {}
            for o, c in zip(OUTPUTS, cells):
                v = "better" if "**better**" in c else "worse" if "**worse**" in c else "no detectable difference"
                by.setdefault(v, []).append(o)
            words.append(f"{a} vs {b}: " + "; ".join(f"{v} on {', '.join(os_)}" for v, os_ in by.items()))
    if words:
        lines += ["", "In words (R², all terrains): " + ". ".join(words) + "."]
    tasks = sorted({k.split(".")[2] for k in m if k.startswith("study.control.") and k.endswith(".score.mean")})
    for task in tasks:
        ctrls = [k.split(".")[3] for k in m if k.startswith(f"study.control.{task}.") and k.endswith(".score.mean")]
        ctrls.sort(key=lambda c: (c != "open_loop", c))
        lines += ["", f"**Control** ({task}, score = the task's reward over the episode; mean over every episode of every replicate):", "",
                  "| controller | score | IQM | vs open loop | vs mpc+action_only |", "|---|---|---|---|---|"]
        for c in ctrls:
            p = f"study.control.{task}.{c}.score"
            vs_ol = "—" if c == "open_loop" else _cmp(m, f"control.{task}", c, "open_loop", "", "{:+.2f}")
            vs_ao = "—" if c in ("open_loop", "mpc+action_only") else _cmp(m, f"control.{task}", c, "mpc+action_only", "", "{:+.2f}")
            lines.append(f"| {c} | {_ci(m, p, '{:.2f}')} | {m[p + '.iqm']:.2f} | {vs_ol} | {vs_ao} |")
    res = stages.get("resources")
    if res:
        lines += ["", f"The study took {_minutes(res['wall_s'])} wall time on the 2-core machine (peak RSS {res['peak_rss_mib'] / 1024:.1f} GiB, "
                  f"workers {res['peak_rss_workers_mib'] / 1024:.1f} GiB)."]
    if main is not None:
        mrun, mm, ms = main
        res = ms.get("resources")
        t = {s: mm.get(f"timings_s.{s}", 0.0) for s in ("gait", "collect", "train", "evaluate", "control")}
        lines += ["", f"The main job (`egoframe run scenarios/forward_grass.yaml`, run `{mrun.name}`): "
                  + (f"{_minutes(res['wall_s'])} wall time, peak RSS {res['peak_rss_mib'] / 1024:.1f} GiB; " if res else "")
                  + "stages " + ", ".join(f"{s} {v:.0f} s" for s, v in t.items())
                  + f"; budget-limited: {'yes' if mm.get('budget_limited') else 'no'}."]
    return "\n".join(lines)


def check_run(run: Path, tool: str, expect=None) -> dict:
    """The scenario (plain data) of the finished run folder ``run``; exits with a message naming
    ``tool`` when the folder is not a finished run (:func:`egoframe.runs.run_status`)
    or when ``expect(scenario)`` returns a problem: a table is never written from the wrong run."""
    import yaml

    from egoframe.runs import run_status

    missing = [n for n in ("scenario.yaml", "metrics.json", "stages.json") if not (run / n).is_file()]
    if missing:
        raise SystemExit(f"{tool}: {run} is not a finished run folder (no {', '.join(missing)}); run the scenario first")
    status = run_status(run)
    if status not in ("complete", "budget-limited"):
        raise SystemExit(f"{tool}: {run} is not a finished run folder (it is {status}); finish the run first; nothing was written")
    try:
        scn = yaml.safe_load((run / "scenario.yaml").read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise SystemExit(f"{tool}: {run / 'scenario.yaml'} is unreadable: {exc}") from None
    if not isinstance(scn, dict):
        raise SystemExit(f"{tool}: {run / 'scenario.yaml'} holds no scenario")
    problem = expect(scn) if expect else None
    if problem:
        raise SystemExit(f"{tool}: {run} {problem}; nothing was written")
    return scn


def check_block(path: Path, tag: str) -> str:
    """The text of ``path``, which holds a ``tag`` block; exits with a message when it does not."""
    if not path.is_file():
        raise SystemExit(f"{path}: no such file to write the {tag} block into; nothing was written")
    text = path.read_text()
    begin, end = f"<!-- {tag}:begin -->", f"<!-- {tag}:end -->"
    if begin not in text or end not in text:
        raise SystemExit(f"{path}: no {begin} … {end} block to replace; nothing was written")
    return text


def replace_block(path: Path, tag: str, body: str) -> None:
    text = check_block(path, tag)
    begin, end = f"<!-- {tag}:begin -->", f"<!-- {tag}:end -->"
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    path.write_text(f"{head}{begin}\n{body.strip()}\n{end}{tail}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", type=Path, help="the study's run folder")
    ap.add_argument("--main", type=Path, default=None, help="a main-job run folder (its wall time and stage times)")
    ap.add_argument("--readme", type=Path, default=REPO / "README.md")
    ap.add_argument("--results", type=Path, default=REPO / "docs" / "results.md")
    args = ap.parse_args()
    check_run(args.study, "study_tables", lambda scn: None if scn.get("name") == "study_forward_grass" else
              f"is a run of scenario {scn.get('name')!r}; README.md and docs/results.md show the study of scenarios/study_forward_grass.yaml")
    if args.main:
        check_run(args.main, "study_tables --main", lambda scn: None if scn.get("name") == "forward_grass" else
                  f"is a run of scenario {scn.get('name')!r}, not of the main job scenarios/forward_grass.yaml")
    m, stages = _load(args.study)
    main_run = (args.main, *_load(args.main)) if args.main else None
    cmd = "python experiments/study_tables.py " + shlex.join(sys.argv[1:])
    if not (args.study / "study.md").is_file():
        raise SystemExit(f"study_tables: {args.study} has no study.md (remake it: egoframe report {args.study}); nothing was written")
    readme = readme_block(args.study, m, stages, main_run, cmd)
    full = (args.study / "study.md").read_text()
    intro = (f"Generated by `{cmd}` from run `{args.study.name}` ({_minutes(_stage_seconds(stages))} of stage time"
             f"{'' if not stages.get('resources') else ', ' + _minutes(stages['resources']['wall_s']) + ' wall'}).")
    check_block(args.readme, "study")  # both files are checked before either is written
    check_block(args.results, "study-full")
    replace_block(args.readme, "study", readme)
    replace_block(args.results, "study-full", intro + "\n\n" + full)
    print(f"wrote {args.readme} and {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
