"""The report that leads with the answer: report.md / report.html, the report's plots and
palette, the third-person episode video, ``egoframe runs`` and ``egoframe report``.

The runs are made once per module by the real pipeline and the real report stage, with
stand-in bodies for the other stages that write small synthesized artifacts of the real
formats (predictions.npz, control.json through the control stage's own writers, a video
through its own ``write_video``): a few seconds, no training."""

from __future__ import annotations

import base64
import html.parser
import json
import re
import shutil
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

SMOKE = (Path(__file__).parent.parent / "scenarios" / "smoke.yaml").resolve()
#: the stand-in control stage raises KeyboardInterrupt while this holds True (an interrupted run)
INTERRUPT = {"control": False}
MODEL_NOISE = {"action_only": 0.9, "imu_ekf": 0.7, "cnn": 0.25, "cnn_imu": 0.4}


# ------------------------------------------------------------------ stand-in stages
def _gait(ctx):
    import cv2

    (ctx.out / "gait.json").write_text(json.dumps({"reward": 1.5, "evaluations": 4, "seconds": 0.1, "params": [0.0] * 4}))
    cv2.imwrite(str(ctx.out / "gait_history.png"), np.full((20, 30, 3), 200, np.uint8))


def _collect(ctx):
    (ctx.out / "summary.json").write_text(json.dumps({"episodes": 4, "rows": 240}))


def _train(ctx):
    models = ctx.scenario.models
    capped = {k: getattr(v.config, "max_seconds", None) is not None for k, v in models.items()}
    (ctx.out / "train.json").write_text(json.dumps({k: {"budget_limited": capped[k]} for k in models}))


def _evaluate(ctx):
    import cv2

    from egoframe.records import MOTION_NAMES
    from egoframe.stages.evaluate import metrics

    rng = np.random.default_rng(ctx.seed % 2**32)
    n = 240
    y = rng.normal(0.0, [0.01, 0.02, 0.005, 0.01, 0.01, 0.03], size=(n, 6))
    tid = np.repeat([0, 1], n // 2)
    held = np.zeros(n, bool)
    held[-40:] = True
    preds = {m: y + MODEL_NOISE.get(m, 0.5) * y.std(axis=0) * rng.normal(size=y.shape) for m in ctx.scenario.models}
    np.savez(ctx.out / "predictions.npz", rows=np.arange(n), motion=y, texture_id=tid, heldout=held,
             textures=np.asarray(["rug", "grids"]), **{f"pred/{m}": p for m, p in preds.items()})
    subsets = {"rug": (tid == 0) & ~held, "grids": (tid == 1) & ~held, "heldout_texture": held, "all": ~held}
    flat = {}
    for terrain, sel in subsets.items():
        for m, p in preds.items():
            got = metrics(p[sel], y[sel])
            for kind in ("rmse", "r2"):
                for o in MOTION_NAMES:
                    flat[f"prediction.{terrain}.{m}.{kind}.{o}"] = got[kind][o]
    (ctx.out / "prediction.json").write_text(json.dumps(flat, indent=1, sort_keys=True))
    (ctx.out / "table.md").write_text("# Prediction accuracy\n\n| model | dy R² |\n|---|---|\n"
                                      + "".join(f"| {m} | {flat[f'prediction.all.{m}.r2.dy']:.3f} |\n" for m in preds))
    cv2.imwrite(str(ctx.out / "fig2.png"), np.full((30, 40, 3), 128, np.uint8))


def _control(ctx):
    from egoframe.control import EpisodeResult
    from egoframe.stages.control import write_outputs, write_video

    if INTERRUPT["control"]:
        raise KeyboardInterrupt
    rng = np.random.default_rng(ctx.seed % 2**32)
    cfg = ctx.scenario.stages.control
    names = ("open_loop",) + tuple(f"mpc+{m}" for m in ctx.scenario.models)
    tasks = [t.plugin for t in ctx.scenario.tasks]
    seeds = [100 + k for k in range(cfg.episodes)]
    T = cfg.steps + 1
    results = {}
    for task in tasks:
        for c in names:
            speed = 0.01 + (0.02 * (1 - MODEL_NOISE.get(c.partition("+")[2], 1.0)) if c != "open_loop" else 0.0)
            eps = []
            for k, seed in enumerate(seeds):
                poses = np.zeros((T, 7))
                poses[:, 1] = np.arange(T) * speed * (1 + 0.1 * rng.normal())
                poses[:, 0] = 0.005 * np.sin(np.arange(T))
                poses[:, 2], poses[:, 3] = 0.2, 1.0
                est = np.full((T, 3), np.nan) if c == "open_loop" else np.stack([poses[:, 0], poses[:, 1] * 1.1, np.zeros(T)], 1)
                y_net = float(poses[-1, 1])
                eps.append(EpisodeResult(
                    controller=c, task=task, episode=k, seed=seed, steps=T - 1, fell=False, unstable=False, x=float(poses[-1, 0]),
                    y=y_net, yaw=0.0, score=10 * y_net, poses=poses, actions=np.zeros((T - 1, 12)), estimates=est,
                    plan_seconds=np.full(T - 1, np.nan)))
            results[(task, c)] = eps
    write_outputs(ctx.out, results, tasks, names, terrain="rug", seeds=seeds)
    first = results[(tasks[0], names[1])][0]
    frames = rng.integers(0, 255, size=(T, 2, 32, 32), dtype=np.uint8)
    write_video(ctx.out, f"video_{tasks[0]}_{names[1].replace('+', '_')}", frames, None, episode=first)


BODIES = {"gait": _gait, "collect": _collect, "train": _train, "evaluate": _evaluate, "control": _control}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A runs root with three runs of the smoke scenario (2 replicates): ``done`` (complete),
    ``capped`` (a training on a wall-clock cap: budget-limited) and ``cut`` (interrupted in control)."""
    import egoframe.pipeline as pipeline_mod
    from egoframe.pipeline import Pipeline
    from egoframe.scenario import load_scenario
    from tests.conftest import swap_stage_functions

    root = tmp_path_factory.mktemp("runs")
    with pytest.MonkeyPatch.context() as mp:
        for name, body in BODIES.items():
            mod = types.ModuleType(f"tests._report_fake_{name}")
            mod.run = body
            mp.setitem(sys.modules, mod.__name__, mod)
        mp.setattr(pipeline_mod, "stage_table", swap_stage_functions(pipeline_mod.stage_table, {n: f"tests._report_fake_{n}:run" for n in BODIES}))
        Pipeline(load_scenario(SMOKE), runs_root=root, run_id="done").run()
        Pipeline(load_scenario(SMOKE, ["models.cnn.max_seconds=100"]), runs_root=root, run_id="capped").run()
        INTERRUPT["control"] = True
        try:
            with pytest.raises(KeyboardInterrupt):
                Pipeline(load_scenario(SMOKE, ["stages.control.episodes=3"]), runs_root=root, run_id="cut").run()
        finally:
            INTERRUPT["control"] = False
    return root


@pytest.fixture(scope="module")
def done(runs):
    return runs / "smoke" / "done"


# ------------------------------------------------------------------ HTML helpers
VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source", "track", "wbr"}


class _Walk(html.parser.HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.media: list[tuple[str, str]] = []  # (tag, src)
        self.refs: list[tuple[str, str, str]] = []  # (tag, attribute, value)
        self.tags: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        a = dict(attrs)
        for name in ("src", "href", "poster", "data"):
            if name in a:
                self.refs.append((tag, name, a[name] or ""))
        if tag in ("img", "source") or (tag == "video" and "src" in a):
            self.media.append((tag, a.get("src") or ""))
        if tag not in VOID:
            self.stack.append(tag)

    def handle_startendtag(self, tag, attrs):
        self.handle_starttag(tag, attrs)
        if tag not in VOID:
            self.stack.pop()

    def handle_endtag(self, tag):
        if tag in VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes <{self.stack[-1] if self.stack else 'nothing'}>")
            if tag in self.stack:
                while self.stack and self.stack.pop() != tag:
                    pass
            return
        self.stack.pop()


def _walk(text: str) -> _Walk:
    w = _Walk()
    w.feed(text)
    w.close()
    return w


# ------------------------------------------------------------------ report.html
def test_every_image_and_video_of_the_page_is_embedded_and_decodes(done):
    page = (done / "report.html").read_text()
    w = _walk(page)
    assert len(w.media) >= 5  # Fig. 2, trajectories, the video, the report's two plots, …
    signatures = {"image/png": (0, b"\x89PNG\r\n\x1a\n"), "image/gif": (0, b"GIF8"), "video/mp4": (4, b"ftyp")}
    kinds = set()
    for tag, src in w.media:
        m = re.fullmatch(r"data:([a-z]+/[a-z0-9.+-]+);base64,([A-Za-z0-9+/=]+)", src)
        assert m, f"<{tag}> does not embed its file: {src[:80]}"
        data = base64.b64decode(m.group(2), validate=True)
        at, sig = signatures[m.group(1)]
        assert data[at : at + len(sig)] == sig, f"<{tag}> {m.group(1)} does not decode to that format"
        kinds.add(m.group(1))
    assert {"image/png", "video/mp4"} <= kinds
    assert "missing file" not in page
    # the video is the control stage's own file, byte for byte
    video = next(src for tag, src in w.media if "video/mp4" in src)
    assert base64.b64decode(video.split(",", 1)[1]) == (done / "video_forward_mpc_action_only.mp4").read_bytes()


def test_the_page_is_well_formed_and_fetches_nothing(done):
    page = (done / "report.html").read_text()
    assert page.startswith("<!DOCTYPE html>")
    w = _walk(page)
    assert not w.errors and not w.stack, (w.errors[:5], w.stack)
    assert "script" not in w.tags and "link" not in w.tags and "iframe" not in w.tags
    for tag, attr, value in w.refs:
        if tag == "a" and attr == "href":
            continue  # a plain link: followed only if a reader clicks it
        assert not re.match(r"(https?:)?//", value.strip(), re.I), f"<{tag} {attr}={value[:60]}> would fetch"
    style = re.search(r"<style>(.*?)</style>", page, re.S).group(1)
    assert "url(" not in style and "@import" not in style


def test_the_summary_comes_first_and_the_configuration_last(done):
    page = (done / "report.html").read_text()
    summary, details = page.index('<section id="summary">'), page.index('<section id="details">')
    table = page.index("<table", summary)
    assert page.index("<h1") < summary < table < details
    assert "<img" not in page[:table] and "<video" not in page[:table]  # nothing tall before the headline table
    assert "<strong>Best model: <code>cnn</code></strong>" in page[summary:details]
    md = (done / "report.md").read_text()
    assert md.startswith("# egoframe report: smoke\n\nScenario `smoke`")
    h2 = re.findall(r"^## (.+)$", md, re.M)
    assert h2[0] == "Summary" and h2[1] == "Comparisons with their uncertainty" and h2[-1] == "Configuration"
    assert {"Gait", "Dataset", "Prediction accuracy (held-out)", "Control scores", "Plots", "Time per stage"} <= set(h2)
    head = md[: md.index("## Comparisons with their uncertainty")]
    assert "| **cnn** |" in head and "**Best model: `cnn`**" in head and "runner-up `cnn_imu`" in head
    assert "**Best controller on forward: `mpc+cnn`**" in head and "| forward | open_loop |" in head
    assert "plots/evaluate_fig2.png" in head and "plots/control_trajectories_forward.png" in head and ".mp4)" in head
    config = md[md.index("## Configuration") :]
    assert "```yaml\nname: smoke\n" in config and config.rstrip().endswith("```")
    assert "- stages: `{" not in md  # the one-line JSON is gone
    assert "Budget-limited" not in md


def test_the_summary_names_the_best_model_with_its_interval_and_verdict(done):
    metrics = json.loads((done / "metrics.json").read_text())
    md = (done / "report.md").read_text()
    m, lo, hi = (metrics[f"study.prediction.all.cnn.r2.dy.{f}"] for f in ("mean", "lo", "hi"))
    assert f"R² dy {m:.3f} [{lo:.3f}, {hi:.3f}]" in md
    verdict = metrics["compare.prediction.all.cnn_vs_cnn_imu.r2.dy.verdict"]
    expect = {"better": "it beats", "worse": "it is worse than"}.get(verdict, "it does not detectably beat")
    assert f"{expect} the runner-up `cnn_imu`" in md
    for k in ("falls", "x_mean", "y_mean", "yaw_mean"):
        assert f"control.forward.mpc+cnn.{k}" in metrics
    s = [metrics[f"study.control.forward.mpc+cnn.score.{f}"] for f in ("mean", "lo", "hi")]
    assert f"| forward | mpc+cnn | {s[0]:.2f} [{s[1]:.2f}, {s[2]:.2f}] | 0 / 2 |" in md


def test_a_budget_limited_run_says_so_first(runs):
    run = runs / "smoke" / "capped"
    md = (run / "report.md").read_text()
    assert md.index("**Budget-limited: not reproducible.**") < md.index("## Summary")
    assert '<p class="banner"><strong>Budget-limited' in (run / "report.html").read_text()
    assert json.loads((run / "metrics.json").read_text())["budget_limited"] is True


@pytest.mark.skipif(shutil.which("chromium") is None, reason="no chromium on this machine")
def test_headless_chromium_renders_the_page_with_the_summary_on_top(done, tmp_path):
    import cv2

    exe = shutil.which("chromium")
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}"]
    shot = tmp_path / "shot.png"
    uri = (done / "report.html").resolve().as_uri()
    res = subprocess.run([exe, *flags, f"--screenshot={shot}", "--window-size=1280,900", uri], capture_output=True, text=True, timeout=180)
    assert shot.is_file() and shot.stat().st_size > 0, res.stderr[-2000:]
    img = cv2.imread(str(shot))
    assert img is not None and img.shape[:2] == (900, 1280) and img.std() > 5  # not a blank page
    dom = subprocess.run([exe, *flags, "--dump-dom", uri], capture_output=True, text=True, timeout=180).stdout
    assert dom.index('id="summary"') < dom.index("<table") < dom.index('id="details"')
    assert "Best model:" in dom[: dom.index('id="details"')]


# ------------------------------------------------------------------ egoframe runs / egoframe report
def test_runs_lists_complete_budget_limited_and_interrupted_runs(runs, capsys):
    from egoframe.cli import main

    assert main(["runs", str(runs)]) == 0
    out = capsys.readouterr().out
    lines = {line.split()[1]: line for line in out.splitlines()[1:]}
    assert out.splitlines()[0].split()[:4] == ["SCENARIO", "RUN", "SEED", "STARTED"]
    assert set(lines) == {"done", "capped", "cut"}
    assert lines["done"].rstrip().endswith("complete") and lines["capped"].rstrip().endswith("budget-limited")
    assert lines["cut"].rstrip().endswith("interrupted")
    metrics = json.loads((runs / "smoke" / "done" / "metrics.json").read_text())
    assert f"cnn {metrics['study.prediction.all.cnn.r2.dy.mean']:.3f}" in lines["done"]
    assert f"forward: mpc+cnn {metrics['study.control.forward.mpc+cnn.score.mean']:.2f}" in lines["done"]
    wall = json.loads((runs / "smoke" / "done" / "stages.json").read_text())["resources"]["wall_s"]
    assert f" {wall:.0f} s " in lines["done"] and " 0 " in lines["done"]  # wall time, seed
    assert main(["runs", str(runs / "nope")]) == 2


def test_a_run_whose_lock_a_live_process_holds_is_running(runs, tmp_path):
    import os

    from egoframe.runs import run_status

    live = tmp_path / "smoke" / "live"
    shutil.copytree(runs / "smoke" / "done", live, symlinks=True)
    assert run_status(live) == "complete"
    (live / ".run.lock").write_text(f"{os.getpid()}\n")
    assert run_status(live) == "running"
    (live / "scenario.yaml").touch()  # a later attempt began, and then the lock went away with it
    (live / ".run.lock").unlink()
    os.utime(live / "stages.json", (1, 1))
    assert run_status(live) == "interrupted"


def test_report_regenerates_identical_metrics_from_the_artifacts(runs, capsys):
    from egoframe.cli import main

    run = runs / "smoke" / "done"
    before = {n: (run / n).read_bytes() for n in ("metrics.json", "report.md", "study.md")}
    (run / "report.html").unlink()
    assert main(["report", str(run)]) == 0
    assert "report.html" in capsys.readouterr().out
    for name, data in before.items():
        assert (run / name).read_bytes() == data, f"{name} changed"
    assert (run / "report.html").stat().st_size > 10_000
    # an interrupted run's report is made from what it has (and it stays listed as interrupted)
    assert main(["report", str(runs / "smoke" / "cut")]) == 0
    assert "No control results" in (runs / "smoke" / "cut" / "report.md").read_text()
    assert main(["report", str(runs)]) == 2


def test_report_never_writes_through_a_symbolic_link(runs, tmp_path, capsys):
    import shutil

    from egoframe.cli import main

    shutil.copytree(runs, tmp_path / "root", symlinks=True)  # a copy of its own: the shared runs stay as they are
    run = tmp_path / "root" / "smoke" / "done"
    outside = tmp_path / "outside"
    outside.mkdir()
    shutil.rmtree(run / "plots")
    (run / "plots").symlink_to(outside)
    assert main(["report", str(run)]) == 2
    assert "plots" in capsys.readouterr().err and not any(outside.iterdir())
    (run / "plots").unlink()
    victim = outside / "victim"
    victim.write_text("keep")
    video = next(run.glob("*.mp4"))
    video.unlink()
    video.symlink_to(victim)
    (run / "plots").mkdir()
    (run / "plots" / "report_prediction_rmse.png").symlink_to(outside / "victim2")
    assert main(["report", str(run)]) == 0
    assert victim.read_text() == "keep" and not (outside / "victim2").exists()
    assert not video.is_symlink() and video.stat().st_size > 100
    assert not any(p.is_symlink() for p in (run / "plots").iterdir())


def test_report_refuses_a_corrupt_artifact_and_odd_folders_get_one_line(runs, tmp_path, capsys):
    import json
    import os
    import shutil

    from egoframe.cli import main

    shutil.copytree(runs, tmp_path / "root", symlinks=True)  # a copy of its own: the shared runs stay as they are
    run = tmp_path / "root" / "smoke" / "done"
    done = (run / "control").resolve()
    copy = tmp_path / "root" / ".cache" / "control-corruptcopy"
    shutil.copytree(done, copy)
    (copy / "control.json").write_text("{bad")
    (run / "control").unlink()
    (run / "control").symlink_to(os.path.relpath(copy, run))
    assert main(["report", str(run)]) == 2
    err = capsys.readouterr().err
    assert "corrupt" in err and "control" in err and "Traceback" not in err
    shutil.rmtree(copy)
    (run / "control").unlink()
    (run / "control").symlink_to(os.path.relpath(done, run))
    (run / "report.md").unlink()
    (run / "report.md").mkdir()  # a folder where the report goes: one line, not a traceback
    assert main(["report", str(run)]) == 2
    assert f"{run / 'report.md'}: Is a directory" in capsys.readouterr().err  # the real path, not a temporary name
    (run / "report.md").rmdir()
    marker = (run / "control").resolve() / "_stage.json"  # an artifact made before checksums: verified as far as it can be,
    info = json.loads(marker.read_text())                # never written into by the report
    marker.write_text(json.dumps({k: v for k, v in info.items() if k != "files"}))
    before = marker.read_bytes()
    assert main(["report", str(run)]) == 0
    assert marker.read_bytes() == before


def test_runs_lists_a_run_with_odd_metrics_and_compare_refuses_one_run_twice(runs, tmp_path, capsys):
    import json
    import shutil

    from egoframe.cli import main

    root = tmp_path / "root"
    shutil.copytree(runs / "smoke" / "done", root / "smoke" / "odd", symlinks=True)
    (root / "smoke" / "odd" / "metrics.json").write_text(json.dumps({"control.forward.score_mean": 1, "budget_limited": "no"}))
    assert main(["runs", str(root)]) == 0
    out = capsys.readouterr().out
    assert "odd" in out and "budget-limited" not in out
    done = str(runs / "smoke" / "done")
    assert main(["compare", done, done]) == 2
    assert "same run folder twice" in capsys.readouterr().err


# ------------------------------------------------------------------ palette and the robot seen from outside
def test_one_colour_per_model_in_every_figure():
    from egoframe.palette import MODEL_COLOURS, OPEN_LOOP, controller_colour, model_colour

    assert controller_colour("mpc+cnn") == model_colour("cnn") == MODEL_COLOURS["cnn"]
    assert controller_colour("open_loop") == OPEN_LOOP
    assert len(set(MODEL_COLOURS.values())) == len(MODEL_COLOURS)
    assert model_colour("my_model") == model_colour("my_model") and model_colour("my_model") not in (OPEN_LOOP, "#000000")
    src = {p: (Path(__file__).parent.parent / "egoframe" / p).read_text() for p in ("stages/evaluate.py", "stages/control.py", "report_plots.py")}
    assert all("model_colour" in s or "controller_colour" in s for s in src.values())


def test_the_third_person_view_draws_the_torso_legs_and_path():
    from egoframe.render import third_person_view

    T = 6
    poses = np.zeros((T, 7))
    poses[:, 1], poses[:, 2], poses[:, 3] = np.linspace(0, 0.1, T), 0.2, 1.0
    feet = [[sx * 0.15, sy * 0.12, 0.0] for sx in (-1, 1) for sy in (-1, 1)]
    hips = [[sx * 0.11, sy * 0.12, 0.2] for sx in (-1, 1) for sy in (-1, 1)]
    links = [{"points": np.array(hips + feet) + [0, p[1], 0], "edges": tuple((i, i + 4) for i in range(4)), "feet": (4, 5, 6, 7)}
             for p in poses]
    est = np.stack([np.zeros(T), np.linspace(0, 0.12, T), np.zeros(T)], 1)
    bare = third_person_view(poses, frames_per_step=2, colour="#1f77b4")
    full = third_person_view(poses, links=links, estimates=est, frames_per_step=2, colour="#1f77b4")
    assert bare.shape == full.shape == (2 * T, 256, 256, 3) and full.dtype == np.uint8
    blue = (np.abs(full[..., 0].astype(int) - 0x1F) < 40) & (full[..., 2] > 120)  # the torso's colour, RGB
    assert blue[-1].sum() > 200
    assert (np.abs(full.astype(int) - bare).sum(axis=-1) > 60).sum() > 300  # legs and the estimate drawn
    assert third_person_view(poses, links=links[:2]).shape == (T, 256, 256, 3)  # an incomplete layout: the torso alone


def test_dart_reports_link_points_only_when_asked_and_a_replay_reproduces_the_episode():
    from egoframe.control import OpenLoopController, run_control_episode
    from egoframe.stages.control import _replay_links
    from egoframe_dart.simulator import DartSimulator

    class Gait:
        def action(self, t):
            return 0.3 * np.sin(np.arange(12) + t)

    class Task:
        name = "forward"

        def score(self, x, y, yaw):
            return y

    sim = DartSimulator()
    assert "links" not in sim.reset(0).info
    res = run_control_episode(sim, None, OpenLoopController(), Gait(), seed=5, steps=3, task=Task())
    links = _replay_links(sim, None, None, res)
    assert links is not None and len(links) == len(res.poses) and sim.record_links is False
    pts = links[-1]["points"]
    assert pts.shape == (17, 3) and len(links[-1]["feet"]) == 4 and np.isfinite(pts).all()
    assert abs(pts[0, 2] - res.poses[-1, 2]) < 1e-9  # the torso's origin is the recorded pose
    assert (pts[list(links[-1]["feet"]), 2] < 0.06).all()  # feet near the ground


def test_a_damage_scenario_leads_with_detection_and_recovery():
    from egoframe.stages.report import damage_summary

    assert damage_summary({"prediction.all.cnn.r2.dy": 0.5}) == []
    m = {"adaptation.score.intact": 16.9, "adaptation.score.intact_std": 1.0, "adaptation.score.damaged": 2.8,
         "adaptation.score.damaged_std": 2.0, "adaptation.score.adapted": 11.8, "adaptation.score.adapted_std": 1.5,
         "adaptation.recovered_fraction": 0.64, "adaptation.detected_fraction": 1.0, "adaptation.detection_delay_steps": 8.6,
         "adaptation.false_alarm_rate": 0.0, "adaptation.damage": '{"shank_scale": 0.5}', "adaptation.model": "cnn"}
    text = "\n".join(damage_summary(m))
    assert text.startswith("### Damage: detection and recovery")
    assert "16.90 ± 1.00" in text and "| 0.64 |" in text and "8.6" in text and "standard deviation" in text


def test_a_stopped_or_failed_attempt_says_so_and_a_later_start_forgets_it(runs, tmp_path):
    from egoframe.runs import run_status

    run = tmp_path / "smoke" / "x"
    shutil.copytree(runs / "smoke" / "done", run, symlinks=True)
    log = run / "run.log"
    text = log.read_text()
    start = next(line for line in text.splitlines() if ": egoframe " in line and ", run " in line)
    assert run_status(run) == "complete"
    log.write_text(text + "2026-01-01 00:00:01,000 INFO egoframe: stopping after stage collect (--until)\n")
    assert run_status(run) == "stopped"  # even with the report.md of an earlier attempt or of `egoframe report`
    log.write_text(text + "2026-01-01 00:00:01,000 ERROR egoframe: stage train r1 failed\nTraceback ...\n")
    assert run_status(run) == "failed"
    log.write_text(log.read_text() + start + "\n")  # a new attempt began: its own outcome counts
    assert run_status(run) != "failed"
