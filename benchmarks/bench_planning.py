"""Planning time per control step of the ``mpc`` planner (greedy, CEM, MPPI).

Two predictors: ``linear`` (a trivial model: the planner's and the score function's own
overhead) and ``cnn`` (the default visual self-model of the ``cnn`` plugin — a residual on an
``action_only`` base, both with untrained weights, a 5×128×128 context — timing does not depend
on the weights). Prints the machine, its
load and the versions, then one line per (predictor, planner mode): mean and p95 milliseconds
per step. The timing loop is the harness's (``egoframe.bench.time_mpc``, also behind the
``plan`` figure of ``egoframe bench``, which times the default greedy planner with a trained cnn).

    python benchmarks/bench_planning.py [--steps 30] [--threads 2] [--warmup 3]

Each line gives the wall and the CPU milliseconds per step; "bf16" plans under
``stages.control.plan_precision: bf16`` (the self-model ability ``plan_precision``).

The first few dozen cnn plans of a process are several times slower than the later ones (the
allocator and oneDNN warming up: measured 190 ms → 10–25 ms per greedy step after ~30 plans on
the 2-core machine); ``--warmup 40`` measures the steady state, the default 3 the figures in
docs/control.md.
"""

from __future__ import annotations

import argparse

import numpy as np

from egoframe.bench import load_avg, machine_line, time_mpc
from egoframe.control import MPCController
from egoframe.records import Observation
from egoframe.registry import Registry

MODES = {
    "greedy N=50": {},
    "cem H=3 N=50 it=3": {"mode": "cem", "horizon": 3, "iterations": 3},
    "mppi H=3 N=50 it=2": {"mode": "mppi", "horizon": 3, "iterations": 2},
    "mppi H=3 N=512 it=6": {"mode": "mppi", "horizon": 3, "iterations": 6, "candidates": 512},  # TD-MPC2's sizes
    "mppi H=3 N=512 it=6 bf16": {"mode": "mppi", "horizon": 3, "iterations": 6, "candidates": 512, "_precision": "bf16"},
}


class Linear:
    name = "linear"

    def start_episode(self):
        pass

    def observe(self, obs, action):
        self.frames = obs.frames

    def predict(self, c):
        m = np.zeros((len(c), 6))
        m[:, 1] = 0.05 * c[:, :6].mean(1)
        m[:, 5] = 0.1 * c[:, 6:].mean(1)
        return m


def cnn_model():
    """The default ``cnn``: a visual residual on an ``action_only`` base (both untrained)."""
    import torch

    from egoframe.learn.normalization import Normalizer
    from egoframe_baselines.config import ActionOnlyConfig
    from egoframe_baselines.model import ActionOnlyModel
    from egoframe_cnn.config import CnnConfig
    from egoframe_cnn.model import CnnModel

    norm = Normalizer.fit(np.random.default_rng(0).normal(size=(100, 6)))
    base = ActionOnlyModel(ActionOnlyConfig())
    base.net, base.y_norm, base.s_norm = base._build_net(), norm, norm
    base.start_episode()
    m = CnnModel(CnnConfig())
    m.set_base(base)
    m.frame_shape = (5, 128, 128)
    m.net, m.y_norm, m.s_norm = m._build_net(), norm, norm
    m.start_episode()
    n_params = sum(p.numel() for p in m.net.parameters()) + sum(p.numel() for p in base.net.parameters())
    return m, n_params, torch.get_num_threads()


def _has_plan_precision(model) -> bool:
    try:
        return bool(model.supports("plan_precision"))
    except (AttributeError, ValueError):  # not a SelfModel, or an egoframe from before the ability
        return False


def obs(rng):
    return Observation(rng.integers(0, 255, (5, 128, 128), dtype=np.uint8), np.zeros((60, 6)), np.zeros(12), np.zeros(7), np.zeros(6))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--warmup", type=int, default=3, help="untimed plans before each mode's timed ones (default 3)")
    args = ap.parse_args()
    import egoframe_mpc.plugin
    import egoframe_tasks.plugin

    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    reg = Registry()
    reg.register_module(egoframe_mpc.plugin, "mpc")
    reg.register_module(egoframe_tasks.plugin, "tasks")
    print(machine_line())
    models = {"linear": (Linear(), 0, None)}
    try:
        models["cnn"] = cnn_model()
    except Exception as exc:  # noqa: BLE001
        print(f"cnn unavailable: {type(exc).__name__}: {exc}")
    for mname, (model, n_params, threads) in models.items():
        if n_params:
            print(f"cnn: {n_params} parameters, torch threads {threads}")
        for label, cfg in MODES.items():
            cfg = dict(cfg)
            precision = cfg.pop("_precision", "fp32")
            if _has_plan_precision(model):
                model.set_plan_precision(precision)  # (stages.control.plan_precision)
            elif precision != "fp32":
                continue
            planner = reg.build("planner", "mpc", cfg)
            ctrl = MPCController(model, planner, reg.build("task", "forward"))
            rng = np.random.default_rng(0)
            n = args.steps + args.warmup
            observations = [obs(rng) for _ in range(n)]
            actions = [rng.uniform(-1, 1, 12) for _ in range(n)]
            nominals = [np.clip(rng.normal(0, 0.3, (planner.horizon, 12)), -1, 1) for _ in range(n)]
            times, cpu, _observe = time_mpc(ctrl, observations, actions, lambda t: nominals[t], args.steps, warmup=args.warmup)
            ms, cpu_ms = np.array(times) * 1e3, np.array(cpu) * 1e3
            print(f"{mname:7s} {label:20s} plan+exec-predict {ms.mean():7.2f} ms/step (p95 {np.percentile(ms, 95):7.2f}), "
                  f"CPU {cpu_ms.mean():7.2f} ms/step")
    print(f"load average at the end: {(load_avg() or ['?'])[0]}")


if __name__ == "__main__":
    main()
