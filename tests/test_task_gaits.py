"""A nominal gait per task and data that covers the gaits (fake world, tiny budgets).

* the gait stage climbs one gait per task, each on that task's own step reward (checked by
  re-scoring every gait with every task's objective), writes ``gait.json`` (first task, with the
  ``gaits`` index) and ``gait_<task>.json``;
* a task's gait does not depend on the other tasks of the scenario (a forward-only scenario keeps
  its one forward gait), explicit gaits per task, the old ``stages.gait.objective``;
* collection mixes the gaits in the declared proportions, per texture, records each episode's
  gait, and walks each episode with its own gait; one gait = the plain one-gait data;
* evaluation subsets per gait only when there is more than one.
"""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from egoframe.dataset import Dataset
from egoframe.errors import ConfigError
from egoframe.seeding import derive_seed
from egoframe.stages import collect, gait
from egoframe.world import WorldSpec
from tests import stage_helpers as h

TASKS = ("forward", "backward", "turn_left")
ONE_GEN = {"generations": 1}


@pytest.fixture(scope="module")
def reg():
    return h.registry()


@pytest.fixture(scope="module")
def multi(reg, tmp_path_factory):
    out = tmp_path_factory.mktemp("gaits")
    h.run_stage(gait, h.scenario(tasks=TASKS, gait_stage=ONE_GEN), reg, out)
    return out


def _objective(reg, sc, params, task_name, sigma=0.0):
    """The gait stage's objective of ``params`` under task ``task_name`` (the stage's own rollout seeds)."""
    cfg = sc.stages.gait
    ws = WorldSpec.from_scenario(sc, reg, textures=False)
    seeds = [derive_seed(sc.seed, "gait", "rollout", k) for k in range(cfg.rollout_episodes)]
    return gait.evaluate_candidate(ws, reg.build("gait", sc.gait.plugin, sc.gait.config), np.asarray(params), seeds,
                                   cfg.rollout_steps, reg.build("task", task_name), cfg.fall_penalty, cfg.reward_scale, sigma)


def test_a_noise_aware_climb_scores_its_candidates_under_the_same_noise(reg, tmp_path):
    """stages.gait.rollout_sigma: every candidate is scored under the action noise drawn from the
    rollout seeds (the same noise for each: common random numbers); 0 is the noise-blind objective."""
    stage = {**ONE_GEN, "rollout_sigma": 0.1}
    sc = h.scenario(tasks=("forward",), gait_stage=stage)
    h.run_stage(gait, sc, reg, tmp_path)
    doc = json.loads((tmp_path / "gait.json").read_text())
    assert doc["rollout_sigma"] == 0.1
    noisy = _objective(reg, sc, doc["params"], "forward", 0.1)
    assert doc["reward"] == pytest.approx(noisy, rel=1e-12, abs=1e-12)
    assert noisy == _objective(reg, sc, doc["params"], "forward", 0.1)  # the noise comes from the seeds
    assert noisy != _objective(reg, sc, doc["params"], "forward")


def test_a_gait_per_task_climbed_on_its_own_reward(reg, multi):
    sc = h.scenario(tasks=TASKS, gait_stage=ONE_GEN)
    files = {"forward": "gait.json", "backward": "gait_backward.json", "turn_left": "gait_turn_left.json"}
    docs = {t: json.loads((multi / f).read_text()) for t, f in files.items()}
    assert docs["forward"]["gaits"] == files  # the index: task → its gait's file
    assert gait.gait_files(multi) == files and gait.gait_index(multi) == files
    for t, d in docs.items():
        assert d["name"] == t and d["objective_task"] == t and d["reward_scale"] == 50.0
        assert (multi / ("gait_history.png" if t == "forward" else f"gait_history_{t}.png")).is_file()
        # the recorded reward is the task's own objective of the gait
        assert d["reward"] == pytest.approx(_objective(reg, sc, d["params"], t), rel=1e-12, abs=1e-12)
    # one generation from a shared start with the same proposals (common random numbers): each gait is the
    # best of the same candidates under its own task's objective, so no other task's gait beats it there
    for t in TASKS:
        own = _objective(reg, sc, docs[t]["params"], t)
        for other in TASKS:
            assert own >= _objective(reg, sc, docs[other]["params"], t) - 1e-12, (t, other)
    assert docs["backward"]["verify"]["forward_m_mean"] < docs["forward"]["verify"]["forward_m_mean"]
    assert docs["backward"]["params"] != docs["forward"]["params"]
    # load_gait picks each task's gait; without a task the first one's
    for t in TASKS:
        assert np.array_equal(gait.load_gait(multi, reg, sc.gait, task=t).params, docs[t]["params"])
    assert np.array_equal(gait.load_gait(multi, reg, sc.gait).params, docs["forward"]["params"])
    with pytest.raises(Exception, match="no gait for task 'goto'"):
        gait.load_gait(multi, reg, sc.gait, task="goto")


def test_a_tasks_gait_does_not_depend_on_the_other_tasks(reg, multi, tmp_path):
    """A forward-only scenario gets the forward gait of the multi-task one; no task, or the old
    ``objective: forward``, the same gait too (the one-forward-gait scenarios keep their gait)."""
    want = json.loads((multi / "gait.json").read_text())
    for i, kw in enumerate([{"tasks": ("forward",)}, {"tasks": ()}, {"tasks": ("backward", "turn_left"),
                                                                      "gait_stage": {**ONE_GEN, "objective": "forward"}}]):
        out = tmp_path / f"g{i}"
        h.run_stage(gait, h.scenario(**{"gait_stage": ONE_GEN, **kw}), reg, out)
        doc = json.loads((out / "gait.json").read_text())
        assert doc["params"] == want["params"] and doc["history"] == want["history"], kw
        assert sorted(p.name for p in out.glob("gait*.json")) == ["gait.json"]
    # the old shared objective: one gait for every task
    assert set(doc["gaits"].values()) == {"gait.json"} and set(doc["gaits"]) == {"backward", "turn_left"}
    assert doc["name"] == "forward"


def test_the_same_task_twice_shares_one_gait(reg, multi, tmp_path):
    h.run_stage(gait, h.scenario(tasks=("forward", "backward", "forward"), gait_stage=ONE_GEN), reg, tmp_path)
    doc = json.loads((tmp_path / "gait.json").read_text())
    assert doc["gaits"] == {"forward": "gait.json", "backward": "gait_backward.json", "forward_2": "gait.json"}
    assert sorted(p.name for p in tmp_path.glob("gait*.json")) == ["gait.json", "gait_backward.json"]
    assert doc["params"] == json.loads((multi / "gait.json").read_text())["params"]
    # the mix may name either task of a shared gait: their weights add up
    summary = h.run_stage(collect, h.scenario(tasks=("forward", "backward", "forward"), collect={"gait_mix": {"forward_2": 1, "backward": 1}}),
                          reg, tmp_path / "c", {"gait": tmp_path})
    assert summary["per_gait_episodes"] == {"forward": 6, "backward": 6}  # 10 + 2 held-out episodes


def test_gaits_given_per_task(reg, multi, tmp_path):
    p = [0.05] * 16
    sc = h.scenario(tasks=TASKS, gait_stage={**ONE_GEN, "gaits": {"backward": {"params": p},
                                                                 "turn_left": {"path": str(multi / "gait_backward.json")}}})
    h.run_stage(gait, sc, reg, tmp_path)
    back = json.loads((tmp_path / "gait_backward.json").read_text())
    left = json.loads((tmp_path / "gait_turn_left.json").read_text())
    assert back["params"] == p and back["given"] == {"params": p} and back["history"] == []
    assert left["params"] == json.loads((multi / "gait_backward.json").read_text())["params"]
    assert json.loads((tmp_path / "gait.json").read_text())["params"] == json.loads((multi / "gait.json").read_text())["params"]
    with pytest.raises(ConfigError, match="name no task"):
        h.run_stage(gait, h.scenario(tasks=("forward",), gait_stage={"gaits": {"sideways": {"params": p}}}), reg, tmp_path / "x")


def test_objective_setting_migration(reg, tmp_path):
    with pytest.raises(ConfigError, match="not a task plugin"):
        h.run_stage(gait, h.scenario(tasks=("forward",), gait_stage={"objective": "sideways"}), reg, tmp_path)
    from egoframe.stages.configs import GaitStageConfig

    with pytest.raises(ConfigError, match="one shared gait"):
        GaitStageConfig(objective="forward", gaits={"forward": {"params": [0.0]}})
    with pytest.raises(ConfigError, match="params"):
        GaitStageConfig(gaits={"forward": {"params": ["a"]}})
    with pytest.raises(ConfigError, match="gone"):
        gait.step_reward("forward", 0.0, 0.1, 0.0)


def test_scenario_validation_names_tasks_and_gaits():
    """`egoframe validate`: the gait settings must name the scenario's tasks, gaits and task plugins."""
    from egoframe.scenario import load_scenario

    with pytest.raises(ConfigError) as e:
        load_scenario("scenarios/smoke.yaml", ["stages.gait.objective=sideways", "stages.collect.gait_mix.backward=1"])
    text = str(e.value)
    assert "stages.gait.objective" in text and "unknown task plugin 'sideways'" in text and "gait_mix.backward" in text
    with pytest.raises(ConfigError, match="no task named 'backward'"):
        load_scenario("scenarios/smoke.yaml", ["stages.gait.gaits.backward.params=[0.1]"])
    scn = load_scenario("scenarios/goto_grass.yaml", ["stages.collect.gait_mix.goto_left30=2"])
    assert scn.stages.collect.gait_mix == {"goto_left30": 2}


# ----------------------------------------------------------------- collection
def test_round_robin_and_assignment():
    assert Counter(collect.round_robin(10, {"a": 1, "b": 1})) == {"a": 5, "b": 5}
    seq = collect.round_robin(12, {"a": 2, "b": 1, "c": 0})
    assert Counter(seq) == {"a": 8, "b": 4} and all(abs(seq[:n].count("a") - 2 * n / 3) <= 1 for n in range(1, 13))
    cfg = h.scenario(collect={"episodes": 48, "texture_seeds": 4, "holdout_episodes": 8}).stages.collect
    plans = collect.plan_episodes(7, ["t0", "t1"], cfg, {"f": 1.0, "b": 1.0, "l": 2.0})
    base = collect.plan_episodes(7, ["t0", "t1"], cfg)
    # the gait does not move an episode's texture, texture seed or seed
    assert [(p.texture, p.texture_seed, p.seed, p.heldout) for p in plans] == [(p.texture, p.texture_seed, p.seed, p.heldout) for p in base]
    for held in (False, True):
        for tex in ("t0", "t1"):
            c = Counter(p.gait for p in plans if p.heldout == held and p.texture == tex)
            n = sum(c.values())
            for g, w in {"f": 0.25, "b": 0.25, "l": 0.5}.items():
                assert abs(c[g] - w * n) <= 1, (held, tex, c)
    # not tied to the texture seed: with 4 texture seeds and equal shares of 4 gaits, a seed sees several gaits
    plans4 = collect.plan_episodes(7, ["t0", "t1"], cfg, dict.fromkeys("abcd", 1.0))
    seeds_gaits = Counter((p.texture_seed, p.gait) for p in plans4 if not p.heldout)
    assert all(len({g for (s, g) in seeds_gaits if s == seed}) > 1 for seed in {s for s, _ in seeds_gaits})
    assert {p.gait for p in collect.plan_episodes(7, ["t0"], cfg, {"only": 1.0})} == {"only"}


@pytest.fixture(scope="module")
def distinct(reg, tmp_path_factory):
    """Three clearly different gaits (given: the shared layout's start point with its offsets moved)."""
    from egoframe_cpg.gait import LAYOUTS

    p0 = LAYOUTS["shared"].initial.copy()
    back, left = p0.copy(), p0.copy()
    back[10:16] += 0.5
    left[10:16] -= 0.5
    out = tmp_path_factory.mktemp("distinct")
    sc = h.scenario(tasks=TASKS, gait_stage={"generations": 0, "gaits": {"backward": {"params": back.tolist()},
                                                                          "turn_left": {"params": left.tolist()}}})
    h.run_stage(gait, sc, reg, out)
    return out


def test_mixed_dataset(reg, distinct, tmp_path):
    multi = distinct
    sc = h.scenario(tasks=TASKS, gait_stage=ONE_GEN,
                    collect={"episodes": 12, "holdout_episodes": 4, "gait_mix": {"forward": 2, "backward": 1, "turn_left": 1}})
    summary = h.run_stage(collect, sc, reg, tmp_path / "c", {"gait": multi})
    ds = Dataset(tmp_path / "c" / "dataset")
    eps = ds.episodes
    assert all(e["gait"] in TASKS for e in eps) and ds.gaits[0] in TASKS and set(ds.gaits) == set(TASKS)
    train = Counter(e["gait"] for e in eps if e["episode"] < 12)
    assert train == {"forward": 6, "backward": 3, "turn_left": 3}
    assert summary["per_gait_episodes"] == dict(Counter(e["gait"] for e in eps))
    prov = ds.meta["provenance"]
    assert set(prov["gaits"]) == set(TASKS) and prov["gait_mix"] == {"forward": 0.5, "backward": 0.25, "turn_left": 0.25}
    # every episode walked its own gait (plus the σ noise): its actions are nearest to that gait's
    gens = {t: gait.load_gait(multi, reg, sc.gait, task=t) for t in TASKS}
    of_row = ds.gait_of_rows()
    steps, acts = np.asarray(ds.step), np.asarray(ds.action, np.float64)
    for e in eps:
        rows = np.flatnonzero(np.asarray(ds.episode) == e["episode"])
        err = {t: np.mean((acts[rows] - np.stack([g.action(int(s)) for s in steps[rows]])) ** 2) for t, g in gens.items()}
        assert min(err, key=err.get) == e["gait"], (e["episode"], e["gait"], err)
        assert err[e["gait"]] < 0.1 < min(v for t, v in err.items() if t != e["gait"])
        assert set(of_row[rows]) == {e["gait"]}
    # the same data with another shard count
    h.run_stage(collect, h.scenario(tasks=TASKS, gait_stage=ONE_GEN, collect={"episodes": 12, "holdout_episodes": 4, "shards": 3,
                                                                             "gait_mix": {"forward": 2, "backward": 1, "turn_left": 1}}),
                reg, tmp_path / "c3", {"gait": multi})
    for name in ("action", "motion", "frames"):
        assert (tmp_path / "c" / "dataset" / f"{name}.npy").read_bytes() == (tmp_path / "c3" / "dataset" / f"{name}.npy").read_bytes()
    with pytest.raises(ConfigError, match="name no gait"):
        h.run_stage(collect, h.scenario(tasks=TASKS, collect={"gait_mix": {"goto": 1}}), reg, tmp_path / "c4", {"gait": multi})


def test_one_gait_is_the_plain_data(reg, multi, tmp_path):
    """Mixing only the forward gait gives exactly the data of a forward-only gait artifact."""
    one = tmp_path / "one_gait"
    h.run_stage(gait, h.scenario(tasks=("forward",), gait_stage=ONE_GEN), reg, one)
    a = h.run_stage(collect, h.scenario(tasks=("forward",)), reg, tmp_path / "a", {"gait": one})
    b = h.run_stage(collect, h.scenario(tasks=TASKS, collect={"gait_mix": {"forward": 1}}), reg, tmp_path / "b", {"gait": multi})
    for name in ("action", "motion", "frames", "imu", "pose"):
        assert (tmp_path / "a" / "dataset" / f"{name}.npy").read_bytes() == (tmp_path / "b" / "dataset" / f"{name}.npy").read_bytes()
    assert a["per_gait_episodes"] == b["per_gait_episodes"] == {"forward": a["episodes"]}
    assert Dataset(tmp_path / "a" / "dataset").gaits == ["forward"]


def test_evaluation_subsets_per_gait_only_with_several_gaits():
    from egoframe.stages.evaluate import _subsets

    class DS:
        textures = ["rug", "grass"]
        texture_id = np.array([0, 0, 1, 1, 0, 1])
        episode = np.array([0, 0, 1, 1, 2, 3])

        def __init__(self, gaits):
            self.meta = {"episodes": [{"episode": k, "gait": g} for k, g in enumerate(gaits)]}

        @property
        def gaits(self):
            return list(dict.fromkeys(e["gait"] for e in self.meta["episodes"]))

        gait_of_rows = Dataset.gait_of_rows

    class Split:
        test = np.arange(6)
        heldout_texture = np.zeros(0, np.int64)

    two = _subsets(DS(["forward", "backward", "forward", "backward"]), Split())
    assert list(two) == ["rug", "grass", "gait_forward", "gait_backward", "all"]
    assert two["gait_backward"].tolist() == [2, 3, 5]
    assert list(_subsets(DS(["forward"] * 4), Split())) == ["rug", "grass", "all"]
