"""The ``cpg`` gait generator: contract suite, layouts, hill climbing on the fake robot."""

from __future__ import annotations

import numpy as np
import pytest

from egoframe.testing.gait import check_gait_generator
from egoframe_cpg.config import CPGConfig
from egoframe_cpg.gait import LAYOUTS, CPGGait


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_contract(layout):
    check_gait_generator(lambda: CPGGait(CPGConfig(layout=layout)))


def test_layout_sizes_and_registry():
    from egoframe.registry import Registry
    import egoframe_cpg.plugin

    assert {k: v.n for k, v in LAYOUTS.items()} == {"shared": 16, "free": 36, "trot": 10}
    assert CPGConfig().layout == "trot"
    reg = Registry()
    reg.register_module(egoframe_cpg.plugin, "cpg")
    g = reg.build("gait", "cpg", {"layout": "free", "period": 6})
    assert isinstance(g, CPGGait) and g.n_params == 36 and g.period == 6


def test_eq1_free_layout_exact():
    g = CPGGait(CPGConfig(layout="free", period=8))
    a = np.linspace(-0.5, 0.5, 12)
    b = np.linspace(0, 3, 12)
    c = np.linspace(0.2, -0.2, 12)
    g.with_params(np.concatenate([a, b, c]))
    for t in range(10):
        np.testing.assert_allclose(g.action(t), np.clip(a * np.sin(2 * np.pi * t / 8 + b) + c, -1, 1))
    assert np.array_equal(g.action(3), g.action(11)), "the period is 8 control steps"


def test_shared_layout_matches_reference_table():
    """original_spec.md §4.1: phases per leg, hind/front groups, mirrored inner offsets."""
    g = CPGGait(CPGConfig(layout="shared", inner_offsets="mirrored"))
    p = np.arange(1, 17) / 20.0
    _, _, c_sym = CPGGait(CPGConfig(layout="shared")).coefficients(p)
    assert (c_sym[0], c_sym[9], c_sym[3], c_sym[6]) == (p[10], p[10], p[11], p[11])
    a, b, c = g.coefficients(p)
    assert list(a[[0, 9]]) == [p[0]] * 2 and list(a[[3, 6]]) == [p[1]] * 2
    for leg in range(4):
        assert np.all(b[3 * leg : 3 * leg + 3] == p[2 + leg])
    assert list(a[[1, 10]]) == [p[6]] * 2 and list(a[[4, 7]]) == [p[7]] * 2
    assert list(a[[2, 11]]) == [p[8]] * 2 and list(a[[5, 8]]) == [p[9]] * 2
    assert (c[0], c[9]) == (p[10], -p[10]) and (c[3], c[6]) == (p[11], -p[11])
    assert list(c[[1, 10]]) == [p[12]] * 2 and list(c[[4, 7]]) == [p[13]] * 2
    assert list(c[[2, 11]]) == [p[14]] * 2 and list(c[[5, 8]]) == [p[15]] * 2


def test_population_structure():
    g = CPGGait(CPGConfig(layout="shared", population=20, from_scratch=4))
    parent = g.params.copy()
    cands = g.propose(parent, np.random.default_rng(0))
    assert len(cands) == 19  # + the kept parent = 20
    changed = [np.flatnonzero(c != parent) for c in cands[:15]]
    assert all(len(ix) <= 1 for ix in changed), "each copy re-draws one coefficient"
    assert len({int(ix[0]) for ix in changed if len(ix)}) == 15, "copies re-draw different coefficients"
    assert all(np.sum(c != parent) > 8 for c in cands[15:]), "the last 4 are drawn from scratch"


def test_wall_time_budget_stops():
    g = CPGGait(CPGConfig(layout="trot"))
    res = g.optimize(lambda b: [0.0] * len(b), np.random.default_rng(0), generations=10_000, wall_time_s=0.05)
    assert 0 < len(res.history) < 10_000


def test_initial_length_checked():
    from egoframe.errors import ConfigError

    with pytest.raises(ConfigError, match="must have 10 values"):  # a cross-field rule of the config
        CPGGait(CPGConfig(layout="trot", initial=(0.1, 0.2)))


def test_hill_climbing_improves_on_fake_robot():
    from tests import fakes
    from egoframe.stages.gait import evaluate_candidate
    from egoframe.world import BuiltSpec, WorldSpec
    from egoframe_tasks.tasks import Forward

    ws = WorldSpec(BuiltSpec("simulator", "fake", "fake", "tests.fakes:FakeSimulator", fakes.FakeSimConfig()))
    g = CPGGait(CPGConfig(layout="shared", initial=tuple([0.0] * 16)))

    def evaluate(batch):
        return [evaluate_candidate(ws, g, p, [1], 24, Forward(), 1000.0) for p in batch]

    start = evaluate([g.params])[0]
    res = g.optimize(evaluate, np.random.default_rng(0), generations=8, population=10)
    assert res.reward > start + 1.0, (start, res.reward)


def test_mirror_swaps_the_left_and_right_legs():
    p = np.array([0.3, 0.1, -0.2, 0.8, 0.3, -0.2, 0.4, 4.9, 3.3, 0.37])  # an asymmetric trot (a turn)
    plain, mirrored = CPGGait(CPGConfig()), CPGGait(CPGConfig(mirror=True))
    for t in range(4):
        a, m = plain.action(t, p), mirrored.action(t, p)
        for leg, twin in ((0, 3), (1, 2), (2, 1), (3, 0)):  # LH, LF, RF, RH
            np.testing.assert_array_equal(m[3 * leg : 3 * leg + 3], a[3 * twin : 3 * twin + 3])
    check_gait_generator(lambda: CPGGait(CPGConfig(mirror=True)))


def test_the_mirror_of_a_turn_turns_the_other_way_on_the_dart_robot():
    pytest.importorskip("dartpy")
    from egoframe.planar import start_frame_path
    from egoframe_dart.config import CameraConfig, DartConfig, ImuConfig
    from egoframe_dart.simulator import DartSimulator

    p = np.array([0.3, 0.1, -0.2, 0.8, 0.3, -0.2, 0.4, 4.9, 3.3, 0.37])
    ends = []
    for mirror in (False, True):
        gait = CPGGait(CPGConfig(mirror=mirror))
        sim = DartSimulator(DartConfig(camera=CameraConfig(enabled=False), imu=ImuConfig(preset="ideal")))
        poses = [np.asarray(sim.reset(0).base_pose)]
        for t in range(12):
            poses.append(np.asarray(sim.step(gait.action(t, p)).base_pose))
        ends.append(start_frame_path(np.array(poses))[-1])
    (x, y, yaw), (mx, my, myaw) = ends
    assert abs(yaw) > 0.05  # it turns
    assert myaw == pytest.approx(-yaw, abs=1e-6) and mx == pytest.approx(-x, abs=1e-6) and my == pytest.approx(y, abs=1e-6)
