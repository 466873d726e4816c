"""Built-in randomizers: the Randomizer contract suite, Table-1 distributions, per-frame application."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from egoframe.errors import ConfigError
from egoframe.interfaces import WorldKnobs
from egoframe.registry import default_registry
from egoframe.testing.randomizer import check_distribution, check_randomizer

stats = pytest.importorskip("scipy.stats")

NAMES = (
    "texture_crop",
    "texture_rotation",
    "texture_translation",
    "brightness",
    "blur",
    "torque_limit",
    "torque_scale",
    "position_noise",
    "friction",
)


@pytest.fixture(scope="module")
def registry():
    return default_registry()


def build(registry, name, cfg=None):
    return registry.build("randomizer", name, cfg)


def test_all_registered(registry):
    assert set(NAMES) <= set(registry.names("randomizer"))


@pytest.mark.parametrize("name", NAMES)
def test_contract(registry, name):
    check_randomizer(lambda: build(registry, name), varies=name != "position_noise")


def test_moments_probabilities_and_where_applied(registry):
    expect = {
        "texture_crop": ("episode", 1.0, False),
        "texture_rotation": ("episode", 1.0, False),
        "texture_translation": ("episode", 1.0, False),
        "brightness": ("frame", 0.5, True),
        "blur": ("frame", 0.5, True),
        "torque_limit": ("step", 1.0, False),
        "torque_scale": ("step", 1.0, False),
        "position_noise": ("step", 1.0, False),
        "friction": ("episode", 1.0, False),
    }
    for name, (moment, p, train) in expect.items():
        r = build(registry, name)
        assert (r.moment, r.probability, r.training_augmentation) == (moment, p, train), name
    assert build(registry, "blur", {"at": "collect"}).training_augmentation is False
    assert build(registry, "brightness", {"at": "collect", "probability": 0.2}).probability == 0.2


# Table 1 of the supplement: each randomizer's draws follow its row (KS / chi-square tests).
TABLE_1 = [
    ("texture_crop", lambda v: v["value"], lambda: stats.uniform(0.1, 0.9)),
    ("texture_rotation", lambda v: v["value"], lambda: stats.uniform(-math.pi, 2 * math.pi)),
    ("texture_translation", lambda v: [v["x"], v["y"]], lambda: stats.uniform(-3, 6)),
    ("brightness", lambda v: v["factor"], lambda: stats.uniform(0.1, 9.9)),
    ("blur", lambda v: v["sigma"], lambda: stats.uniform(0.1, 4.9)),
    ("torque_limit", lambda v: v["value"], lambda: stats.uniform(1.5, 0.5)),
    ("torque_scale", lambda v: v["value"], lambda: stats.uniform(0.833, 0.278)),
    ("friction", lambda v: v["value"], lambda: stats.uniform(0.5, 0.49)),
]


@pytest.mark.parametrize("name,extract,dist", TABLE_1, ids=[t[0] for t in TABLE_1])
def test_table1_distribution(registry, name, extract, dist):
    check_distribution(build(registry, name), extract, dist(), n=3000, seed=11)


def test_blur_kernel_is_odd_and_uniform(registry):
    r = build(registry, "blur")
    # kernel = 2·j + 1 with j uniform in {1..20}, i.e. the odd sides 3..41
    check_distribution(r, lambda v: (v["kernel"] - 1) / 2, stats.randint(1, 21), discrete=True, n=4000)
    ks = {r.sample(np.random.default_rng(s))["kernel"] for s in range(400)}
    assert ks <= set(range(3, 42, 2)) and {3, 41} <= ks


def test_torque_limit_is_per_joint(registry):
    v = build(registry, "torque_limit").sample(np.random.default_rng(0))["value"]
    assert len(v) == 12 and len(set(v)) == 12
    knobs = WorldKnobs()
    build(registry, "torque_limit").apply(knobs, v and {"value": v})
    assert knobs.torque_limit.shape == (12,)
    shared = build(registry, "torque_limit", {"n_joints": 0})
    knobs2 = WorldKnobs()
    shared.apply(knobs2, shared.sample(np.random.default_rng(0)))
    assert isinstance(knobs2.torque_limit, float) and 1.5 <= knobs2.torque_limit <= 2.0


def test_position_noise_sets_the_std(registry):
    knobs = WorldKnobs()
    r = build(registry, "position_noise")
    r.apply(knobs, r.sample(np.random.default_rng(0)))
    assert knobs.position_noise_std == 0.05
    r2 = build(registry, "position_noise", {"std": 0.1})
    r2.apply(knobs, r2.sample(np.random.default_rng(0)))
    assert knobs.position_noise_std == 0.1


def test_knob_values(registry):
    knobs = WorldKnobs()
    rng = np.random.default_rng(4)
    for name, field in [("texture_crop", "texture_crop"), ("texture_rotation", "texture_rotation"), ("friction", "friction")]:
        r = build(registry, name)
        v = r.sample(rng)
        r.apply(knobs, json.loads(json.dumps(v)))
        assert getattr(knobs, field) == v["value"]
    r = build(registry, "texture_translation")
    v = r.sample(rng)
    r.apply(knobs, v)
    assert knobs.texture_translation == (v["x"], v["y"])


def test_distribution_check_can_fail(registry):
    with pytest.raises(AssertionError, match="do not follow"):
        check_distribution(build(registry, "friction"), lambda v: v["value"], stats.uniform(0.5, 0.6), n=3000)
    with pytest.raises(AssertionError, match="outside the support"):
        check_distribution(build(registry, "friction"), lambda v: v["value"], stats.uniform(0.6, 0.39), n=500)
    with pytest.raises(AssertionError):  # uniform over every kernel side, not only odd ones
        check_distribution(build(registry, "blur"), lambda v: v["kernel"], stats.randint(3, 42), discrete=True)


def test_brightness(registry):
    r = build(registry, "brightness")
    frame = np.array([[0, 10, 100], [200, 255, 26]], np.uint8)
    out = r.apply_frame(frame, {"factor": 2.0})
    assert out.tolist() == [[0, 20, 200], [255, 255, 52]]
    assert r.apply_frame(frame, {"factor": 0.5}).tolist() == [[0, 5, 50], [100, 128, 13]]
    log = build(registry, "brightness", {"distribution": "log_uniform"})
    check_distribution(log, lambda v: math.log(v["factor"]), stats.uniform(math.log(0.1), math.log(100)))


def test_blur_is_per_frame_and_2d(registry):
    r = build(registry, "blur")
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (5, 24, 24), dtype=np.uint8)
    v = {"kernel": 7, "sigma": 2.0}
    one_by_one = np.stack([r.apply_frame(f, v) for f in frames])
    # an impulse in frame 2 stays in frame 2: nothing leaks across frames
    imp = np.zeros((5, 24, 24), np.uint8)
    imp[2, 12, 12] = 255
    out = np.stack([r.apply_frame(f, v) for f in imp])
    assert out[[0, 1, 3, 4]].max() == 0 and out[2].max() > 0 and out[2, 12, 9:16].min() > 0
    assert one_by_one.shape == frames.shape
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        r.apply_frame(frames, v)


def test_schedule_applies_and_records(registry):
    """Through the core's RandomizationSchedule with a minimal simulator stand-in."""
    from egoframe.randomization import RandomizationSchedule

    class Sim:
        knobs = WorldKnobs()
        step_hook = frame_hook = None

    sim = Sim()
    rs = [build(registry, n) for n in NAMES]
    sched = RandomizationSchedule(sim, rs)
    assert {r.name for r in sched.randomizers} == set(NAMES) - {"brightness", "blur"}  # training-time ones skipped
    sched.begin_episode(7)
    assert 0.5 <= sim.knobs.friction <= 0.99 and 0.1 <= sim.knobs.texture_crop <= 1
    sim.step_hook(0)
    assert sim.knobs.position_noise_std == 0.05 and np.all((1.5 <= sim.knobs.torque_limit) & (sim.knobs.torque_limit <= 2))
    json.dumps([d.values for d in sched.draws])
    first = [(d.randomizer, d.values) for d in sched.draws]
    sched.begin_episode(7)
    sim.step_hook(0)
    assert [(d.randomizer, d.values) for d in sched.draws] == first  # same seed, same draws

    sched2 = RandomizationSchedule(sim, [build(registry, "blur", {"at": "collect", "probability": 1.0})])
    sched2.begin_episode(1)
    sim.step_hook(0)
    f = np.random.default_rng(0).integers(0, 256, (16, 16), dtype=np.uint8)
    assert not np.array_equal(sim.frame_hook(f, 0, 0), f)


def test_bad_configs(registry):
    with pytest.raises(ConfigError, match="probability"):
        build(registry, "friction", {"probability": 1.5})
    with pytest.raises(ConfigError, match="low"):
        build(registry, "friction", {"low": 0.9, "high": 0.6})
    with pytest.raises(ConfigError, match="kernel_max"):
        build(registry, "blur", {"kernel_max": 40})
    with pytest.raises(ConfigError, match="collect"):
        build(registry, "brightness", {"at": "never"})


def test_torque_scale_multiplies_the_robots_own_limits(registry):
    """torque_scale acts on the simulator's nominal limits (a URDF robot's efforts), so the same
    randomizer fits a 1.8 N·m robot and a 55 N·m one."""
    from egoframe_dart.config import DartConfig
    from egoframe_dart.simulator import DartSimulator

    r = build(registry, "torque_scale")
    values = r.sample(np.random.default_rng(3))
    sim = DartSimulator(DartConfig(torque_limit=10.0))
    sim.reset(0)
    r.apply(sim.knobs, values)
    sim.step(np.zeros(12))
    applied = sim._robot.skeleton.getForceUpperLimits()[sim._robot.dof_indices]
    np.testing.assert_allclose(applied, 10.0 * np.asarray(values["value"]))
