"""Measure a scenario's gait: the real gait stage (generations=0 unless an override says otherwise).

    python experiments/verify_gait.py [scenario.yaml] [key=value ...] [--seed N] [--save FILE]
    python experiments/verify_gait.py --table FILE [FILE ...]

Prints the gait's parameters and the stage's ``verify`` block (20 episodes of 56 steps clean, 20 ×
collect.max_steps with σ noise, with and without the randomizers). ``--save`` also writes them,
with the scenario and the overrides, as JSON; ``--table`` prints one markdown row per saved file.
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


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario", nargs="?", default=str(REPO / "scenarios" / "forward_rug.yaml"))
    ap.add_argument("overrides", nargs="*", metavar="key=value", help="scenario overrides, as egoframe run --set takes them")
    ap.add_argument("--seed", type=int, help="the gait stage's seed (default: the pipeline's)")
    ap.add_argument("--save", type=Path, metavar="FILE", help="also write the measurement as JSON")
    ap.add_argument("--table", type=Path, nargs="+", metavar="FILE", help="print the table of saved measurements and exit")
    args = ap.parse_args(argv)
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
