"""Tiny stand-in stage modules for testing the pipeline mechanism (caching, resume, force)."""

from __future__ import annotations

import json
import os

CALLS: list[str] = []
INTERRUPT_AT: set[str] = set()


def _stage(name: str):
    def run(ctx, **_):
        CALLS.append(name)
        (ctx.out / "partial.txt").write_text("started")
        if name in INTERRUPT_AT:
            raise KeyboardInterrupt
        upstream = {k: json.loads((v / "out.json").read_text()) for k, v in ctx.inputs.items() if (v / "out.json").exists()}
        (ctx.out / "out.json").write_text(json.dumps({"stage": name, "seed": ctx.seed, "pid": os.getpid(), "upstream": sorted(upstream)}))

    return run


gait = _stage("gait")
collect = _stage("collect")
train = _stage("train")
evaluate = _stage("evaluate")
control = _stage("control")
adapt = _stage("adapt")
odometry = _stage("odometry")
