"""The scenario entry that gives a task the mirror image of another task's gait.

    python experiments/mirror_gait.py runs/turn_left_grass/t18/gait/gait.json --task turn_right

Reads a gait stage's ``gait.json`` (a ``cpg`` gait) and prints the YAML that gives ``--task`` that
gait's parameters under ``gait: {plugin: cpg, mirror: true}`` (the left and right legs' commands
swapped). On the dart robot, which is left-right symmetric with mirrored joint signs, the mirror
of a gait that turns left by θ turns right by θ (tests/test_cpg.py checks it to 1e-6 on 12 steps),
so a climb of one turn serves both (docs/tasks.md, "turn_right: the mirror of turn_left").
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("gait_json", type=Path, help="a gait stage's gait.json (or gait_<task>.json)")
    ap.add_argument("--task", required=True, help="the task that walks the mirror image")
    args = ap.parse_args()
    try:
        g = json.loads(args.gait_json.read_text())
        params = [float(v) for v in g["params"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"{args.gait_json}: not a gait stage's gait.json ({exc})", file=sys.stderr)
        return 2
    if g.get("plugin") != "cpg":
        print(f"{args.gait_json}: a '{g.get('plugin')}' gait; the mirror option is the cpg plugin's", file=sys.stderr)
        return 2
    source = g.get("objective_task") or g.get("name") or "?"
    print(f"# the {source} gait climbed by the gait stage ({args.gait_json}), mirrored: experiments/mirror_gait.py")
    print("gait: {plugin: cpg, mirror: true}")
    print("stages:\n  gait:\n    gaits:")
    print(f"      {args.task}: {{params: [{', '.join(repr(v) for v in params)}]}}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
