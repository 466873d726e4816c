"""Measure a scenario's gait: the real gait stage (generations=0 unless an override says otherwise).

    python experiments/verify_gait.py [scenario.yaml] [key=value ...] [--seed N] [--save FILE]
    python experiments/verify_gait.py --table FILE [FILE ...]
    python experiments/verify_gait.py --paired FILE [FILE ...] --against FILE [FILE ...]

Prints the gait's parameters and the stage's ``verify`` block (20 episodes of 56 steps clean, 20 ×
collect.max_steps with σ noise, with and without the randomizers). ``--save`` also writes them,
with the scenario and the overrides, as JSON; ``--table`` prints one markdown row per saved file;
``--paired A… --against B…`` the paired differences A − B (the k-th files paired: the same seed).
The stage runs in a temporary folder: nothing is cached or kept there. Its seed is the one the
pipeline gives the gait stage, so that the climb is the one `egoframe run` makes; ``--seed``
replaces it (the hill climbing's outcome depends on it: a sweep over seeds shows by how much).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DEFAULTS = ["stages.gait.generations=0", "stages.gait.verify_episodes=20", "stages.gait.verify_steps=56"]


def measure(scenario: str, overrides: list[str], seed: int | None = None) -> dict:
    """The gait stage's result for ``scenario`` with ``overrides`` (after :data:`DEFAULTS`); ``seed``
    None: the pipeline's stage seed."""
    from egoframe.pipeline import run_stage
    from egoframe.registry import default_registry
    from egoframe.scenario import load_scenario

    reg = default_registry()
    sc = load_scenario(scenario, [*DEFAULTS, *overrides, "executor.plugin=local", "executor.workers=2"], registry=reg)
    t = time.time()
    with tempfile.TemporaryDirectory(prefix="egoframe-verify-") as tmp:
        doc = run_stage(sc, "gait", Path(tmp), registry=reg, seed=seed)
    shown = Path(scenario).resolve()
    shown = str(shown.relative_to(REPO)) if shown.is_relative_to(REPO) else scenario
    return {"scenario": shown, "overrides": overrides, "seed": seed, "params": [round(v, 4) for v in doc["params"]],
            "param_names": doc.get("param_names"), "reward": doc["reward"], "generations": doc["generations"],
            "verify": doc["verify"], "seconds": round(time.time() - t, 1)}


def table(paths: list[Path]) -> str:
    """One markdown row per saved measurement: clean, σ and σ + randomizers speed and falls."""
    lines = ["| command | reward | no noise: forward, lateral / forward, falls | σ: forward, falls | σ + randomizers: forward, falls |",
             "|---|---|---|---|---|"]
    for p in paths:
        d = json.loads(p.read_text())
        v = d["verify"]
        n, r = v["with_noise"], v["with_noise_randomized"]
        seed = [] if d.get("seed") is None else ["--seed", str(d["seed"])]
        command = " ".join(["python experiments/verify_gait.py", d["scenario"], *d["overrides"], *seed])
        lines.append(f"| `{command}` | {d['reward']:.0f} | **{v['forward_speed_mps']:.3f} m/s**, {v['lateral_over_forward']:.2f}, "
                     f"{v['fall_rate']:.0%} | {n['forward_speed_mps'] * 1000:.1f} mm/s, **{n['fall_rate']:.0%}** | "
                     f"{r['forward_speed_mps'] * 1000:.1f} mm/s, **{r['fall_rate']:.0%}** |")
    return "\n".join(lines)


#: (label, path into the verify block, scale, format, higher is better) of the paired table
QUANTITIES = (
    ("no noise: forward, m/s", ("forward_speed_mps",), 1.0, "{:+.3f}", True),
    ("σ: forward, mm/s", ("with_noise", "forward_speed_mps"), 1000.0, "{:+.1f}", True),
    ("σ: falls, percentage points", ("with_noise", "fall_rate"), 100.0, "{:+.0f}", False),
    ("σ + randomizers: forward, mm/s", ("with_noise_randomized", "forward_speed_mps"), 1000.0, "{:+.1f}", True),
    ("σ + randomizers: falls, percentage points", ("with_noise_randomized", "fall_rate"), 100.0, "{:+.0f}", False),
)


def paired(group_a: list[Path], group_b: list[Path], n_boot: int = 2000) -> str:
    """Markdown: A − B of each quantity, the k-th file of A paired with the k-th of B (the same
    climbing seed), with the 95 % bootstrap interval over the pairs and its verdict."""
    from egoframe.stats import compare_scores, span

    saved = [[json.loads(p.read_text()) for p in g] for g in (group_a, group_b)]
    for pa, pb, da, db in zip(group_a, group_b, *saved, strict=True):
        if da.get("seed") != db.get("seed"):
            raise SystemExit(f"verify_gait: {pa} (seed {da.get('seed')}) is paired with {pb} (seed {db.get('seed')}): give "
                             "--paired and --against in the same seed order; nothing was printed")
    docs = [[d["verify"] for d in g] for g in saved]

    def value(v, path):
        for k in path:
            v = v[k]
        return float(v)

    lines = [f"| A − B, {len(group_a)} pairs | mean [95 % interval] | verdict |", "|---|---|---|"]
    for label, path, scale, fmt, higher in QUANTITIES:
        a, b = ([scale * value(v, path) for v in g] for g in docs)
        c = compare_scores("A", "B", a, b, higher_is_better=higher, n_boot=n_boot)
        lines.append(f"| {label} | {span(c.diff, c.lo, c.hi, fmt)} | {c.verdict} |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario", nargs="?", default=str(REPO / "scenarios" / "forward_rug.yaml"))
    ap.add_argument("overrides", nargs="*", metavar="key=value", help="scenario overrides, as egoframe run --set takes them")
    ap.add_argument("--seed", type=int, help="the gait stage's seed (default: the pipeline's)")
    ap.add_argument("--save", type=Path, metavar="FILE", help="also write the measurement as JSON")
    ap.add_argument("--table", type=Path, nargs="+", metavar="FILE", help="print the table of saved measurements and exit")
    ap.add_argument("--paired", type=Path, nargs="+", metavar="FILE", help="saved measurements A (with --against: B, in the same "
                    "order, e.g. the same seeds): print A − B per quantity with its 95 %% bootstrap interval, and exit")
    ap.add_argument("--against", type=Path, nargs="+", metavar="FILE", help="saved measurements B of --paired")
    args = ap.parse_args(argv)
    if args.paired or args.against:
        if not (args.paired and args.against) or len(args.paired) != len(args.against):
            ap.error("--paired and --against take the same number of files (the k-th of each paired)")
        missing = [str(p) for p in (*args.paired, *args.against) if not p.is_file()]
        if missing:
            ap.error(f"no such file: {', '.join(missing)}")
        print(paired(args.paired, args.against))
        return 0
    if args.table:
        missing = [str(p) for p in args.table if not p.is_file()]
        if missing:
            ap.error(f"--table: no such file: {', '.join(missing)}")
        print(table(args.table))
        return 0
    bad = [o for o in args.overrides if "=" not in o]
    if bad:
        ap.error(f"overrides must be key=value, got {', '.join(bad)}")
    result = measure(args.scenario, args.overrides, args.seed)
    print(json.dumps(result, indent=1))
    if args.save:
        sys.path.insert(0, str(REPO / "experiments"))
        from tune_control import write_results

        write_results(args.save, result, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
