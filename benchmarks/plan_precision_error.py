"""What ``plan_precision: bf16`` costs in accuracy, on a run's trained models and its own data.

    python benchmarks/plan_precision_error.py runs/forward_grass/<run-id> [--steps 30] [--episodes 2]

For every MPC-capable model of the run, along ``--episodes`` held-out test episodes of the run's
dataset (``--steps`` observations each), 512 three-step candidate sequences are drawn around the
gait the scenario walks (σ 0.1, as the planner samples them), and scored by the task's reward
(:func:`egoframe.control.make_score_fn`, the function the planner sees) in float32 and in bf16.
Prints per model:

* the prediction error: ``|bf16 − fp32|`` of each candidate's predicted dx, dy, dyaw over the
  spread (std) of the fp32 predictions among the candidates — median and 95th percentile over
  candidates and steps (what the planner compares is the candidates against each other);
* the choice: how often bf16's best sequence is fp32's best, and the regret — fp32's best
  score minus fp32's score of bf16's choice, over the std of the fp32 scores (0: the same
  choice or an equally good one), median and 95th percentile over steps.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--samples", type=int, default=512)
    args = ap.parse_args()

    import torch

    from egoframe.control import SensedObservation, make_score_fn
    from egoframe.control_setup import offline_only
    from egoframe.interfaces import TaskState
    from egoframe.registry import default_registry
    from egoframe.scenario import load_scenario
    from egoframe.stage_artifacts import load_gait, load_model, load_split
    from egoframe.testing.selfmodel import episode_observations

    torch.set_num_threads(1)
    reg = default_registry()
    run = args.run
    scn = load_scenario(run / "scenario.yaml", registry=reg)
    ds, split = load_split(run / "collect")
    test_eps = sorted({int(e) for e in np.asarray(ds.episode)[split.test]})
    gait = load_gait(run / "gait", reg, scn.gait)  # the first task's
    task = scn.tasks[0].build(reg)
    rng = np.random.default_rng(0)
    print(f"run {run}: task {getattr(task, 'name', '?')}, {args.samples} sequences × horizon 3, test episodes {test_eps[:args.episodes]}")
    print("| model | dx err median; p95 | dy err median; p95 | dyaw err median; p95 | same best | regret median; p95 |")
    print("|---|---|---|---|---|---|")
    for key, spec in scn.models.items():
        if offline_only(spec):
            continue
        model = load_model(reg, scn, run / "train", key)
        if not model.supports("plan_precision"):
            continue
        errs, same, regret = [], [], []
        for ep in test_eps[: args.episodes]:
            observations, produced_by, _ = episode_observations(ds, ep)
            model.start_episode()
            for t, (obs, act) in enumerate(zip(observations[: args.steps], produced_by[: args.steps], strict=False)):
                model.observe(SensedObservation(obs), act)
                nominal = np.stack([gait.action(t + h) for h in range(3)])
                seqs = np.clip(nominal[None] + rng.normal(0, 0.1, (args.samples, 3, nominal.shape[1])), -1, 1)
                flat = seqs.reshape(-1, seqs.shape[2])
                model.set_plan_precision("fp32")
                p32 = np.asarray(model.predict(flat), np.float64)
                s32 = make_score_fn(model, task, TaskState())(seqs)
                model.set_plan_precision("bf16")
                p16 = np.asarray(model.predict(flat), np.float64)
                s16 = make_score_fn(model, task, TaskState())(seqs)
                model.set_plan_precision("fp32")
                spread = p32.std(axis=0) + 1e-12
                errs.append(np.abs(p16 - p32)[:, [0, 1, 5]] / spread[[0, 1, 5]])
                pick = int(np.argmax(s16))
                same.append(pick == int(np.argmax(s32)))
                regret.append((s32.max() - s32[pick]) / (s32.std() + 1e-12))
        e = np.concatenate(errs)
        cells = [f"{np.median(e[:, i]):.3f}; {np.percentile(e[:, i], 95):.3f}" for i in range(3)]
        r = np.asarray(regret)
        print(f"| {key} | " + " | ".join(cells) + f" | {np.mean(same):.0%} | {np.median(r):.3f}; {np.percentile(r, 95):.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
