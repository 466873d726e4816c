"""The benchmark harness: :class:`Timer`, :func:`machine_facts`, :class:`Result`, and the fixed
suite that ``egoframe bench`` runs (:func:`run_suite`).

Performance scripts (``benchmarks/``) and the ``egoframe bench`` command share this module, so
that every figure is measured the same way and printed with the machine it came from:

* **Timer**: wall-clock and process CPU time of a block (with ``children=True`` also the CPU
  time of reaped child processes: a collection's workers). A figure per CPU-second is what one
  core delivers; the wall-clock figure drops as soon as other processes share the cores, the
  CPU-second figure far less (shared caches and hyper-threads still lower it: 20–35 % at a load
  of 7–8 on the 2-core machine). Both are reported; compare machines on the CPU-second figures,
  measured at a low load.
* **machine_facts()**: CPU model, logical and usable core counts, the load average, and the
  versions of python, egoframe, numpy, torch and dartpy.
* **Result**: one figure (name, value, unit, whether it is per core, notes, and the wall-clock
  value beside it).

``egoframe bench`` (:func:`run_suite`) runs a fixed small suite on one core (one torch and one
OpenCV thread, collection with one worker) on the built-in components, reached through the
registry like any plugin (the core imports no plugin):

=========  =================================================================================
physics    DART sub-steps per CPU-second of the ``dart`` robot walking the ``cpg`` trot,
           camera off (ideal IMU): the physics limit, in control steps per CPU-second too
control    full control steps per CPU-second of the same robot, camera and IMU on (5 frames
           of 128×128 per step on a 4096² texture)
camera     anti-aliased 128×128 camera frames per CPU-second (:class:`GroundCamera` alone)
collect    samples per CPU-second of the real ``collect`` stage (``run_stage``; one worker;
           one texture, the Table 1 randomizers), process and worker CPU time together
train      training samples per CPU-second of ``cnn`` (standalone) and ``action_only`` (an
           MLP) on a synthetic dataset of 5×128×128 frames (deterministic epoch budgets)
plan       ms per MPC plan: the ``mpc`` planner (its default candidates) scoring with the
           ``cnn`` model on the span objective, after the model observed the step; and at
           TD-MPC2's sizes (MPPI, 512 samples, horizon 3, 6 iterations) in float32 and under
           ``plan_precision: bf16``
=========  =================================================================================

Where the reference system (PyBullet, its own code, measured on the 2-core machine) has a figure
for the same work, the line ends with it (:data:`REFERENCE`), and the collection figure with its
share of the physics limit measured in the same run.

``--quick`` takes about 15 s on the 2-core development machine (20 s at a load of 7), the default
suite about 1.5 minutes. Nothing here is a test: figures are printed, never asserted.
"""

from __future__ import annotations

import json
import math
import os
import platform
import resource
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import attrs

#: the items of the suite, in the order they run
ITEMS = ("physics", "control", "camera", "collect", "train", "plan")

#: the reference system's figures for the same work (its code on PyBullet, measured on the 2-core
#: development machine; wall-clock rates of one process), printed beside egoframe's
REFERENCE = {
    "full control steps": "5.4 steps/s with its camera",
    "collection samples": "5.1 samples/s",
    "training samples: cnn": "≈ 9 samples/s (ResNet-50)",
    "MPC plan (cnn)": "1,240 ms per decision",
}

#: the versions reported with every figure (distribution names)
VERSIONED = ("egoframe", "numpy", "torch", "dartpy")


# ---------------------------------------------------------------------------------- harness
class Timer:
    """Wall-clock and CPU time of a block: ``with Timer() as t: ...`` then ``t.wall``, ``t.cpu``.

    ``cpu`` is this process's CPU time (every thread, user + system); with ``children=True``
    it adds that of the child processes reaped during the block (``RUSAGE_CHILDREN``: an
    executor's workers, once it is closed)."""

    def __init__(self, children: bool = False):
        self.children = children
        self.wall = self.cpu = 0.0

    def _cpu(self) -> float:
        t = time.process_time()
        if self.children:
            r = resource.getrusage(resource.RUSAGE_CHILDREN)
            t += r.ru_utime + r.ru_stime
        return t

    def __enter__(self) -> Timer:
        self.w0, self.c0 = time.perf_counter(), self._cpu()
        return self

    def __exit__(self, *exc) -> None:
        self.wall, self.cpu = time.perf_counter() - self.w0, self._cpu() - self.c0

    def per_cpu_s(self, n: float) -> float:
        """``n`` things per CPU-second of the block."""
        return n / self.cpu if self.cpu > 0 else math.nan

    def per_wall_s(self, n: float) -> float:
        return n / self.wall if self.wall > 0 else math.nan

    def rate(self, n: float) -> str:
        """``"1,234.5 per CPU-second (1,000.2 per wall second)"``."""
        return f"{self.per_cpu_s(n):,.1f} per CPU-second ({self.per_wall_s(n):,.1f} per wall second)"


def cpu_seconds() -> float:
    """User + system CPU time of this process and of its reaped children (the workers)."""
    t = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        r = resource.getrusage(who)
        t += r.ru_utime + r.ru_stime
    return t


def load_avg() -> list[float]:
    """The 1, 5 and 15 minute load averages ([] where the OS has none)."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def versions(names: Iterable[str] = VERSIONED) -> dict[str, str]:
    """python and each distribution's installed version ("-" when it is not installed)."""
    from importlib import metadata

    out = {"python": platform.python_version()}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            mod = sys.modules.get(name)
            out[name] = str(getattr(mod, "__version__", "-"))
    return out


def machine_facts() -> dict[str, Any]:
    """The machine a figure came from: CPU model, logical cores, cores this process may use,
    the load average now, the OS, and the versions (:func:`versions`)."""
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count()
    return {"cpu": cpu_model(), "cores": os.cpu_count(), "usable_cores": usable, "load": load_avg(),
            "os": f"{platform.system()} {platform.release()}", "versions": versions()}


def machine_line(facts: dict[str, Any] | None = None) -> str:
    """One line: ``machine: CPU, N logical CPUs (M usable), load L; python …, egoframe …, …``."""
    f = facts or machine_facts()
    load = f"{f['load'][0]:.2f}" if f["load"] else "?"
    vers = ", ".join(f"{k} {v}" for k, v in f["versions"].items())
    return f"machine: {f['cpu']}, {f['cores']} logical CPUs ({f['usable_cores']} usable), load {load}; {vers}"


@attrs.frozen
class Result:
    """One benchmark figure.

    ``value`` in ``unit``; ``per_core``: measured on process CPU time (what one core delivers,
    whatever shares the machine) rather than the wall clock; ``wall``: the same figure on the
    wall clock (None when not measured)."""

    name: str
    value: float
    unit: str
    per_core: bool = True
    notes: str = ""
    wall: float | None = None

    def line(self, width: int = 34) -> str:
        clock = "per core" if self.per_core else "wall"
        wall = f"; wall {_num(self.wall)}" if self.wall is not None and self.per_core else ""
        notes = f"  — {self.notes}" if self.notes else ""
        ref = f"  [reference: {REFERENCE[self.name]}]" if self.name in REFERENCE else ""
        return f"  {self.name:<{width}} {_num(self.value):>10} {self.unit} ({clock}{wall}){notes}{ref}"


def _num(x: float | None) -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x:,.0f}" if abs(x) >= 100 else f"{x:,.2f}" if abs(x) >= 1 else f"{x:.3g}"


def one_core() -> None:
    """One compute thread for torch and OpenCV (and for OpenMP in processes started later)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import cv2
    import torch

    cv2.setNumThreads(1)
    torch.set_num_threads(1)


# ---------------------------------------------------------------------------- workloads
def noise_texture(n: int = 4096, seed: int = 0, texel_size: float = 0.0025):
    """A blurred-noise ground texture (n² texels): what the camera benchmarks render."""
    import cv2
    import numpy as np

    from .interfaces.texture import TextureImage

    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.integers(0, 256, (n, n), dtype=np.uint8), (0, 0), 3)
    return TextureImage(cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX), texel_size)


def camera_poses(n: int = 64, seed: int = 0) -> list:
    """Camera poses (4×4) over the ground at the robot's height, pitched down ≈ 41°."""
    import numpy as np

    from .sensors.ground_camera import camera_rotation

    rng = np.random.default_rng(seed)
    poses = []
    for _ in range(n):
        T = np.eye(4)
        T[:3, :3] = camera_rotation(math.radians(41 + rng.normal(0, 5)), yaw=rng.uniform(-3, 3), roll=rng.normal(0, 0.1))
        T[:3, 3] = [rng.uniform(-3, 3), rng.uniform(-3, 3), 0.23]
        poses.append(T)
    return poses


def time_camera(n_frames: int, texture=None, antialias: bool = True) -> Timer:
    """Render ``n_frames`` 128×128 frames with :class:`GroundCamera`; the timer of the renders."""
    from .sensors.ground_camera import GroundCamera

    cam = GroundCamera(texture if texture is not None else noise_texture(), antialias=antialias)
    poses = camera_poses()
    with Timer() as tm:
        for i in range(n_frames):
            cam.render(poses[i % len(poses)])
    return tm


def time_steps(sim, n_steps: int, action: Callable[[int], Any], reset_every: int = 100) -> Timer:
    """Step ``sim`` ``n_steps`` control steps with ``action(t)``; an episode that falls, or reaches
    ``reset_every`` steps, is reset (resets are timed too, as in a collection)."""
    sim.reset(0)
    steps = ep = 0
    with Timer() as tm:
        for t in range(n_steps):
            o = sim.step(action(t))
            steps += 1
            if o.done or steps >= reset_every:
                ep, steps = ep + 1, 0
                sim.reset(ep)
    return tm


def time_mpc(controller, observations: Sequence, actions: Sequence, nominal: Callable[[int], Any], steps: int,
             warmup: int = 3, seed: int = 0) -> tuple[list[float], list[float], list[float]]:
    """Per control step: the wall and CPU seconds of ``controller.act`` (the plan, and the
    prediction of the chosen action), and the wall seconds of ``controller.observe`` (the
    model's encoder), over ``steps`` steps after ``warmup`` untimed ones; the observations
    cycle through ``observations`` (with the ``actions`` that produced them)."""
    import numpy as np

    from .control import SensedObservation

    rng = np.random.default_rng(seed)
    controller.start_episode()
    wall, cpu, observe = [], [], []
    for t in range(warmup + steps):
        k = t % len(observations)
        t0 = time.perf_counter()
        controller.observe(SensedObservation(observations[k]), actions[k])
        t1, c1 = time.perf_counter(), time.process_time()
        controller.act(t, nominal(t), rng)
        if t >= warmup:
            wall.append(time.perf_counter() - t1)
            cpu.append(time.process_time() - c1)
            observe.append(t1 - t0)
    return wall, cpu, observe


# ------------------------------------------------------------------------------- the suite
#: the suite's sizes: quick, default
SIZES = {
    True: {"physics": 100, "control": 100, "camera": 1000, "collect": (10, 50), "train": (16, 60), "cnn_epochs": 1.0,
           "mlp_epochs": 10.0, "plan": 20},
    False: {"physics": 1000, "control": 600, "camera": 4000, "collect": (30, 100), "train": (40, 100), "cnn_epochs": 2.0,
            "mlp_epochs": 40.0, "plan": 60},
}

#: the Table 1 randomizers (scenarios/base.yaml)
TABLE1 = ("texture_crop", "texture_rotation", "texture_translation", "brightness", "blur", "torque_limit", "position_noise",
          "friction")


def bench_scenario(episodes: int, max_steps: int) -> dict:
    """The collection benchmark's scenario: the reference setup of ``scenarios/base.yaml`` on one
    texture, one worker, the built-in gait (no hill climbing), ``episodes`` × ``max_steps``."""
    return {
        "name": "bench", "seed": 0,
        "simulator": {"plugin": "dart"},
        "textures": [{"plugin": "rug"}],
        "randomizers": [{"plugin": r} for r in TABLE1],
        "gait": {"plugin": "cpg"},
        "models": {"action_only": {"plugin": "action_only"}},
        "planner": {"plugin": "mpc"},
        "tasks": [{"plugin": "forward"}],
        "executor": {"plugin": "local", "workers": 1},
        "stages": {
            "gait": {"generations": 0, "rollout_steps": 4, "verify_episodes": 1, "verify_steps": 4},
            "collect": {"episodes": episodes, "max_steps": max_steps, "texture_seeds": 1, "holdout_texture_seeds": 0,
                        "holdout_episodes": 0, "shards": 1},
        },
    }


class Suite:
    """The state the items share: the registry, a scratch folder, the synthetic dataset and the
    trained cnn (made once, when the first item needs them)."""

    def __init__(self, quick: bool, scratch: Path, registry=None, overrides: Sequence[str] = ()):
        from .registry import default_registry

        self.quick = quick
        self.size = dict(SIZES[quick])
        self.scratch = Path(scratch)
        self.registry = registry or default_registry()
        #: ``--set``-style overrides of the collection scenario (:func:`bench_scenario`)
        self.overrides = list(overrides)
        self._data = None
        self.cnn = None
        self.physics_limit: float | None = None  # control steps per CPU-second, once measured

    # ------------------------------------------------------------------ shared resources
    def gait(self):
        return self.registry.build("gait", "cpg", {})

    def dataset(self):
        """(dataset, split) of the synthetic training data: 5 frames of 128² and 60 IMU samples per step."""
        if self._data is None:
            from .dataset import split_by_episode
            from .testing.selfmodel import make_synthetic_dataset

            episodes, steps = self.size["train"]
            ds = make_synthetic_dataset(self.scratch / "synthetic", episodes=episodes, steps=steps, size=128, imu_samples=60)
            self._data = (ds, split_by_episode(ds, val_fraction=0.125, test_fraction=0.125, seed=0))
        return self._data

    def model(self, plugin: str, **config):
        budget = {"patience": 100000, "val_max_rows": 256, "device": "cpu"}
        return self.registry.build("self_model", plugin, {**budget, **config})

    # ------------------------------------------------------------------ items
    def physics(self) -> list[Result]:
        sim = self.registry.build("simulator", "dart", {"camera": {"enabled": False}, "imu": {"preset": "ideal"}})
        gait = self.gait()
        n = self.size["physics"]
        tm = time_steps(sim, n, gait.action)
        sub = n * sim.config.substeps
        self.physics_limit = tm.per_cpu_s(n)
        return [
            Result("physics: DART sub-steps", tm.per_cpu_s(sub), "sub-steps/CPU-s", wall=tm.per_wall_s(sub),
                   notes=f"dart robot, cpg trot, camera off; {n} control steps × {sim.config.substeps} sub-steps"),
            Result("physics limit", tm.per_cpu_s(n), "control steps/CPU-s", wall=tm.per_wall_s(n),
                   notes="what the physics alone allows (the ceiling of the control and collect figures)"),
        ]

    def control(self) -> list[Result]:
        sim = self.registry.build("simulator", "dart", {})
        sim.set_texture(noise_texture())
        gait = self.gait()
        n = self.size["control"]
        sim.reset(0)  # the first reset builds the texture pyramid: not timed
        tm = time_steps(sim, n, gait.action)
        cam = sim.config.camera
        return [Result("full control steps", tm.per_cpu_s(n), "steps/CPU-s", wall=tm.per_wall_s(n),
                       notes=f"dart robot, camera {cam.width}×{cam.height} × {len(sim.config.frame_substeps)} frames/step, "
                             f"IMU {sim.config.imu.preset}; {n} steps")]

    def camera(self) -> list[Result]:
        n = self.size["camera"]
        tm = time_camera(n, noise_texture())
        return [Result("camera frames", tm.per_cpu_s(n), "frames/CPU-s", wall=tm.per_wall_s(n),
                       notes=f"128×128 anti-aliased, 4096² texture; {n} frames")]

    def collect(self) -> list[Result]:
        from .pipeline import run_stage
        from .scenario import apply_overrides, build_scenario

        episodes, max_steps = self.size["collect"]
        data = apply_overrides(bench_scenario(episodes, max_steps), self.overrides, {})

        def scenario(*over: str):
            return build_scenario(apply_overrides(data, list(over), {}), registry=self.registry)

        gait_dir = self.scratch / "gait"  # the gait to collect with: the built-in trot, measured briefly (untimed)
        run_stage(scenario("stages.collect.max_steps=4"), "gait", gait_dir, registry=self.registry, seed=0)
        # a one-episode warm-up (imports, the texture, the world: the one-worker executor runs in this process and
        # keeps them), so that the figure is the collection's own rate
        run_stage(scenario("stages.collect.episodes=1", "stages.collect.max_steps=2"), "collect", self.scratch / "warm",
                  inputs={"gait": gait_dir}, registry=self.registry, seed=0)
        with Timer(children=True) as tm:
            s = run_stage(scenario(), "collect", self.scratch / "collect", inputs={"gait": gait_dir}, registry=self.registry, seed=0)
        rows = int(s["rows"])
        rate = tm.per_cpu_s(rows)
        share = f"; {rate / self.physics_limit:.0%} of the physics limit above" if self.physics_limit else ""
        return [Result("collection samples", rate, "samples/CPU-s", wall=tm.per_wall_s(rows),
                       notes=f"collect stage, 1 worker, {rows} rows ({episodes} episodes ≤ {max_steps} steps), rug + Table 1 "
                             f"randomizers, after a one-episode warm-up; writing and splitting the dataset included{share}")]

    def train(self) -> list[Result]:
        import torch

        ds, split = self.dataset()
        torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))])  # the first optimiser imports torch._dynamo (seconds): not timed
        out = []
        for label, plugin, cfg in (("cnn", "cnn", {"base": None, "max_epochs": self.size["cnn_epochs"]}),
                                   ("action_only", "action_only", {"max_epochs": self.size["mlp_epochs"]})):
            m = self.model(plugin, **cfg)
            with Timer() as tm:
                rep = m.fit(ds, split.train, split.val, seed=0)
            seen = int(rep.samples_seen)
            out.append(Result(f"training samples: {label}", tm.per_cpu_s(seen), "samples/CPU-s", wall=tm.per_wall_s(seen),
                              notes=f"{seen} samples ({rep.epochs:g} epoch{'s' if rep.epochs != 1 else ''} of {len(split.train)} rows, 5×128² frames, "
                                    f"validation included; the fit's own figure: {rep.samples_per_s:,.0f} samples/s)"))
            if label == "cnn":
                self.cnn = m
        return out

    def plan(self) -> list[Result]:
        import numpy as np

        from .control import MPCController
        from .stages.configs import ControlStageConfig
        from .testing.selfmodel import episode_observations

        ds, split = self.dataset()
        if self.cnn is None:  # the planning time does not depend on how well the model is trained
            self.cnn = self.model("cnn", base=None, max_epochs=0.25)
            self.cnn.fit(ds, split.train, split.val, seed=0)
        planner = self.registry.build("planner", "mpc", {})
        objective = ControlStageConfig().score_on
        ctrl = MPCController(self.cnn, planner, self.registry.build("task", "forward"), score_on=objective)
        observations, produced_by, _ = episode_observations(ds, int(np.asarray(ds.episode)[split.test[0]]))
        gait = self.gait()
        horizon = int(getattr(planner, "horizon", 1))

        def nominal(t: int):
            return np.stack([gait.action(t + h) for h in range(horizon)])

        n = self.size["plan"]
        wall, cpu, observe = time_mpc(ctrl, observations[1:], produced_by[1:], nominal, n)
        cfg = planner.config
        out = [Result("MPC plan (cnn)", 1000 * float(np.mean(cpu)), "ms CPU/plan", wall=1000 * float(np.mean(wall)),
                      notes=f"mpc {cfg.mode}, {cfg.candidates} candidates, horizon {cfg.horizon}, {objective} objective; "
                            f"mean of {n} steps; p95 wall {1000 * float(np.percentile(wall, 95)):.2f} ms; the model's observe "
                            f"{1000 * float(np.mean(observe)):.2f} ms more")]
        big = self.registry.build("planner", "mpc", {"mode": "mppi", "candidates": 512, "horizon": 3, "iterations": 6})

        def nominal3(t: int):
            return np.stack([gait.action(t + h) for h in range(3)])

        for precision in ("fp32", "bf16"):
            self.cnn.set_plan_precision(precision)
            ctrl = MPCController(self.cnn, big, self.registry.build("task", "forward"))
            wall, cpu, _ = time_mpc(ctrl, observations[1:], produced_by[1:], nominal3, n, warmup=10)
            out.append(Result(f"MPC plan TD-MPC2 sizes ({precision})", 1000 * float(np.mean(cpu)), "ms CPU/plan",
                              wall=1000 * float(np.mean(wall)),
                              notes=f"mppi, 512 samples × horizon 3 × 6 iterations with the cnn, plan_precision {precision}; "
                                    f"mean of {n} steps after 10 untimed"))
        self.cnn.set_plan_precision("fp32")
        return out


def check_items(only: Sequence[str] | None) -> tuple[str, ...]:
    """The items ``only`` names (all when empty), in suite order; a ValueError for an unknown one."""
    import difflib

    if not only:
        return ITEMS
    for name in only:
        if name not in ITEMS:
            close = difflib.get_close_matches(name, ITEMS, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise ValueError(f"unknown benchmark '{name}'; benchmarks: {', '.join(ITEMS)}{hint}")
    return tuple(i for i in ITEMS if i in only)


def run_suite(quick: bool = False, only: Sequence[str] | None = None, echo: Callable[[str], None] | None = None,
              registry=None, scratch: Path | None = None, facts: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run the suite (or the items ``only`` names) on one core; returns the report:
    ``{"quick", "items", "machine" (facts at the start: ``facts`` or measured now), "load_end",
    "seconds", "results": [Result …]}``. ``echo`` gets each figure's line as it is measured."""
    import logging
    import shutil

    items = check_items(only)
    echo = echo or (lambda msg: None)
    one_core()
    facts = facts or machine_facts()
    logging.getLogger("egoframe.stage").setLevel(logging.WARNING)
    own = scratch is None
    folder = Path(tempfile.mkdtemp(prefix="egoframe-bench-")) if own else Path(scratch)
    results: list[Result] = []
    t0 = time.perf_counter()
    try:
        suite = Suite(quick, folder, registry=registry)
        for item in items:
            got = getattr(suite, item)()
            for r in got:
                echo(r.line())
            results += got
    finally:
        if own:
            shutil.rmtree(folder, ignore_errors=True)
    return {"quick": quick, "items": list(items), "machine": facts, "load_end": load_avg(),
            "seconds": time.perf_counter() - t0, "results": results}


def header_lines(report_or_facts: dict[str, Any], quick: bool, items: Sequence[str]) -> list[str]:
    facts = report_or_facts.get("machine", report_or_facts)
    what = "the quick suite" if quick else "the suite"
    if tuple(items) != ITEMS:
        what += f" ({', '.join(items)})"
    return [f"egoframe bench: {what} on one core (1 torch / OpenCV thread; collection with 1 worker)", machine_line(facts)]


def report_text(report: dict[str, Any]) -> str:
    """The report as ``egoframe bench`` prints it."""
    lines = header_lines(report, report["quick"], report["items"])
    lines += [r.line() for r in report["results"]]
    lines.append(footer_line(report))
    return "\n".join(lines) + "\n"


def footer_line(report: dict[str, Any]) -> str:
    start = report["machine"]["load"]
    end = report["load_end"]
    fmt = lambda xs: f"{xs[0]:.2f}" if xs else "?"  # noqa: E731
    return (f"load average {fmt(start)} at start, {fmt(end)} at end; {report['seconds']:.1f} s. Per-core figures (CPU time) "
            "depend far less on the load than wall figures, but shared caches and cores still lower them on a busy machine")


def report_json(report: dict[str, Any]) -> str:
    data = {**report, "results": [attrs.asdict(r) for r in report["results"]]}
    return json.dumps(data, indent=1, default=str)


__all__ = [
    "ITEMS", "REFERENCE", "Result", "Suite", "Timer", "camera_poses", "check_items", "cpu_seconds", "load_avg", "machine_facts", "machine_line",
    "noise_texture", "one_core", "report_json", "report_text", "run_suite", "time_camera", "time_mpc", "time_steps", "versions",
]
