"""Replicated studies and seed spaces in the pipeline (stand-in stages), and the paired
comparisons of models and controllers (:mod:`egoframe.comparisons`) on data with known answers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from egoframe import comparisons as cmp
from egoframe.errors import EgoframeError
from egoframe.seeding import derive_seed, stage_seed
from tests.test_pipeline import _run

PER_REPLICATE = ["train", "evaluate", "control"]


def _seeds(run_dir, prefix=""):
    return {s: json.loads((run_dir / prefix / s / "out.json").read_text())["seed"] for s in PER_REPLICATE}


# ------------------------------------------------------------------ seeds
def test_stage_seeds_replicate_zero_is_the_plain_run_and_the_spaces_never_meet():
    assert stage_seed(5, "train") == derive_seed(5, "confirmation", "stage", "train")
    assert stage_seed(5, "train", replicate=0) != stage_seed(5, "train", replicate=1)
    conf = {stage_seed(root, s, replicate=r) for root in range(20) for s in ("gait", "collect", "train", "control") for r in range(4)}
    tune = {stage_seed(root, s, space="tuning", replicate=r) for root in range(20) for s in ("gait", "collect", "train", "control") for r in range(4)}
    assert len(conf) == len(tune) == 20 * 4 * 4
    assert not conf & tune
    with pytest.raises(ValueError, match="seed spaces"):
        stage_seed(0, "train", space="testing")


# ------------------------------------------------------------------ pipeline
def test_replicates_rerun_only_the_replicated_stages_with_seeds_of_their_own(tmp_path, fake_stages):
    run_dir = _run(tmp_path, "study.replicates=3")
    assert fake_stages.CALLS == ["gait", "collect", *PER_REPLICATE, *PER_REPLICATE, *PER_REPLICATE]
    seeds = [_seeds(run_dir)] + [_seeds(run_dir, f"replicates/r{r}") for r in (1, 2)]
    for stage in PER_REPLICATE:
        assert len({s[stage] for s in seeds}) == 3
    for r in (1, 2):  # replicates read the shared dataset
        up = json.loads((run_dir / f"replicates/r{r}/train/out.json").read_text())["upstream"]
        assert up == ["collect"]
    stages = json.loads((run_dir / "stages.json").read_text())
    assert set(stages["replicates"]) == {"1", "2"} and set(stages["replicates"]["1"]) == set(PER_REPLICATE)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["study.replicates"] == 3 and metrics["budget_limited"] is False

    fake_stages.CALLS.clear()
    _run(tmp_path, "study.replicates=3", run_id="again")
    assert fake_stages.CALLS == []  # every replicate cached and reused
    fake_stages.CALLS.clear()
    plain = _run(tmp_path, run_id="plain")
    assert fake_stages.CALLS == []  # replicate 0 is the plain run
    assert _seeds(plain) == seeds[0]


def test_replicates_with_their_own_datasets_and_until(tmp_path, fake_stages):
    _run(tmp_path, "study.replicates=2", "study.share_dataset=false")
    assert fake_stages.CALLS == ["gait", "collect", *PER_REPLICATE, "collect", *PER_REPLICATE]
    fake_stages.CALLS.clear()
    _run(tmp_path / "b", "study.replicates=3", until="train")
    assert fake_stages.CALLS == ["gait", "collect", "train", "train", "train"]


def test_tuning_seed_space_gives_every_stage_other_seeds_and_other_artifacts(tmp_path, fake_stages):
    conf = _run(tmp_path)
    fake_stages.CALLS.clear()
    tune = _run(tmp_path, "study.seed_space=tuning", run_id="t")
    assert fake_stages.CALLS == ["gait", "collect", *PER_REPLICATE]
    for stage in ("gait", "collect", *PER_REPLICATE):
        a = json.loads((conf / stage / "out.json").read_text())["seed"]
        b = json.loads((tune / stage / "out.json").read_text())["seed"]
        assert a != b
    assert json.loads((tune / "metrics.json").read_text())["study.seed_space"] == "tuning"


# ------------------------------------------------------------------ comparisons
def _predictions(rng, n=600, noise_a=0.5, noise_b=1.0, models=("a", "b")):
    y = rng.normal(size=(n, 6))
    rows = np.arange(n)
    sub = {"t0": np.arange(0, n, 2), "t1": np.arange(1, n, 2), "all": np.arange(n)}
    noise = {"a": noise_a, "b": noise_b}
    preds = {m: y + noise.get(m, 1.0) * rng.normal(size=y.shape) for m in models}
    return cmp.Predictions(rows, y, sub, preds)


def test_prediction_study_finds_the_better_model_on_every_terrain_and_output():
    rng = np.random.default_rng(0)
    reps = [_predictions(rng) for _ in range(3)]
    summary, cmps = cmp.prediction_study(reps, ["a", "b"], n_boot=300, level=0.95)
    assert {t for t, _ in cmps} == {"t0", "t1", "all"}
    for _, c in cmps:
        assert c.a == "a" and c.b == "b" and c.replicates == 3
        assert c.verdict == "better", c
        assert c.lo <= c.diff <= c.hi
        assert (c.diff < 0) == c.metric.startswith("rmse")
    m, lo, hi = summary["all"]["a.r2.dx"]
    truth = np.mean([1 - np.sum((r.preds["a"][:, 0] - r.motion[:, 0]) ** 2) / np.sum((r.motion[:, 0] - r.motion[:, 0].mean()) ** 2) for r in reps])
    assert m == pytest.approx(truth) and lo < m < hi


def test_prediction_study_of_a_model_against_itself_and_of_equal_models():
    rng = np.random.default_rng(1)
    rep = _predictions(rng, noise_a=1.0, noise_b=1.0)
    twin = cmp.Predictions(rep.rows, rep.motion, rep.subsets, {"a": rep.preds["a"], "a2": rep.preds["a"].copy(), "b": rep.preds["b"]})
    _, cmps = cmp.prediction_study([twin], ["a", "a2", "b"], n_boot=300, level=0.95)
    same = [c for t, c in cmps if c.b == "a2"]
    assert same and all(c.diff == 0 and c.lo == 0 and c.hi == 0 and c.verdict == "no detectable difference" for c in same)
    equal = [c for t, c in cmps if t == "all" and c.b == "b"]
    assert sum(c.verdict != "no detectable difference" for c in equal) <= 1  # a null: at most a rare false alarm


def test_control_study_pairs_episodes_and_flattens_with_verdicts():
    rng = np.random.default_rng(2)
    base = rng.normal(10, 3, size=(3, 20))  # a shared per-episode difficulty: pairing removes it
    reps = [{("forward", "open_loop"): base[r], ("forward", "mpc+m"): base[r] + 0.8 + 0.2 * rng.normal(size=20)} for r in range(3)]
    summary, cmps = cmp.control_study(reps, n_boot=500, level=0.95)
    (task, c), = cmps
    assert task == "forward" and {c.a, c.b} == {"open_loop", "mpc+m"}
    c = cmp.find(cmps, "forward", "mpc+m", "open_loop")
    assert c.verdict == "better" and c.diff == pytest.approx(0.8, abs=0.2) and c.p_improvement > 0.9
    assert summary["forward.mpc+m"]["episodes"] == 60
    flat = cmp.flatten({}, [], summary, cmps)
    key = f"compare.control.forward.{cmps[0][1].a}_vs_{cmps[0][1].b}"
    assert flat[f"{key}.verdict"] in ("better", "worse") and f"{key}.lo" in flat
    assert "study.control.forward.open_loop.score.iqm" in flat


def test_find_orients_a_comparison_both_ways():
    rng = np.random.default_rng(3)
    _, cmps = cmp.prediction_study([_predictions(rng)], ["a", "b"], n_boot=200, level=0.95)
    ab = cmp.find(cmps, "all", "a", "b", "r2.dy")
    ba = cmp.find(cmps, "all", "b", "a", "r2.dy")
    assert ba.diff == -ab.diff and ba.lo == -ab.hi and ab.verdict == "better" and ba.verdict == "worse"


def _fake_run(root, name, rows, motion, preds, seeds, scores):
    run = root / name
    (run / "evaluate").mkdir(parents=True)
    (run / "control").mkdir()
    (run / "stages.json").write_text("{}")
    np.savez(run / "evaluate" / "predictions.npz", rows=rows, motion=motion, texture_id=np.zeros(len(rows), np.int16),
             heldout=np.zeros(len(rows), bool), textures=np.asarray(["grass"]), **{f"pred/{k}": v for k, v in preds.items()})
    data = {"control.seeds": seeds, **{f"control.forward.{c}.scores": list(map(float, s)) for c, s in scores.items()}}
    (run / "control" / "control.json").write_text(json.dumps(data))
    return run


def test_compare_runs_pairs_same_named_models_and_refuses_runs_that_share_nothing(tmp_path):
    rng = np.random.default_rng(4)
    y = rng.normal(size=(400, 6))
    rows = np.arange(400)
    seeds = [11, 12, 13, 14, 15, 16]
    base = rng.normal(5, 2, size=6)
    a = _fake_run(tmp_path, "A", rows, y, {"m": y + 0.3 * rng.normal(size=y.shape)}, seeds, {"mpc+m": base + 1.0})
    b = _fake_run(tmp_path, "B", rows, y, {"m": y + 1.0 * rng.normal(size=y.shape)}, seeds, {"mpc+m": base})
    text = cmp.compare_runs([a, b], n_boot=300)
    assert "| m | tmp" not in text and "A vs" in text.replace(f"{tmp_path.name}/", "")
    assert "**better**" in text and "mpc+m" in text
    other_rows = _fake_run(tmp_path, "C", rows + 1, y, {"m": y}, seeds, {"mpc+m": base})
    with pytest.raises(EgoframeError, match="do not share their test rows"):
        cmp.compare_runs([a, other_rows])
    other_seeds = _fake_run(tmp_path, "D", rows, y, {"m": y}, [1, 2, 3, 4, 5, 6], {"mpc+m": base})
    with pytest.raises(EgoframeError, match="same episode seeds"):
        cmp.compare_runs([a, other_seeds])
    with pytest.raises(EgoframeError, match="not a finished run folder"):
        cmp.compare_runs([a, tmp_path])


def test_compare_command_prints_the_tables_and_refuses_unpaired_runs_with_exit_2(tmp_path):
    from tests.conftest import run_cli

    rng = np.random.default_rng(5)
    y = rng.normal(size=(200, 6))
    a = _fake_run(tmp_path, "A", np.arange(200), y, {"m": y + 0.2 * rng.normal(size=y.shape)}, [1, 2, 3], {"mpc+m": np.ones(3)})
    b = _fake_run(tmp_path, "B", np.arange(200), y, {"m": y + 0.9 * rng.normal(size=y.shape)}, [1, 2, 3], {"mpc+m": np.zeros(3)})
    res = run_cli("compare", str(a), str(b), "--bootstrap", "200")
    assert res.returncode == 0, res.stderr
    assert "Prediction on `all`" in res.stdout and "**better**" in res.stdout
    c = _fake_run(tmp_path, "C", np.arange(200), y, {"m": y}, [7, 8, 9], {"mpc+m": np.zeros(3)})
    res = run_cli("compare", str(a), str(c))
    assert res.returncode == 2 and "same episode seeds" in res.stderr and "Traceback" not in res.stderr
