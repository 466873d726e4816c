"""Contract suite for :class:`egoframe.interfaces.Randomizer` plugins, plus a statistical check.

::

    from egoframe.testing.randomizer import check_randomizer, check_distribution

    def test_my_randomizer():
        check_randomizer(lambda: MyRandomizer(MyConfig()))

    def test_my_distribution():
        import scipy.stats
        check_distribution(MyRandomizer(MyConfig()), lambda v: v["value"], scipy.stats.uniform(0.5, 0.49))

``check_distribution`` needs scipy (a test-only dependency).
"""

from __future__ import annotations

import json
import pickle
from collections.abc import Callable
from typing import Any

import attrs
import numpy as np

from ..interfaces import Randomizer, WorldKnobs
from ..interfaces.randomizer import apply_frame_at, takes_frame_index

_MOMENTS = ("episode", "step", "frame")


def _knob_state(k: WorldKnobs) -> dict[str, Any]:
    out = {}
    for f in attrs.fields(type(k)):
        v = getattr(k, f.name)
        out[f.name] = np.asarray(v, dtype=float).tolist() if v is not None else None
    return out


def check_randomizer(
    factory: Callable[[], Randomizer],
    *,
    frame_shape: tuple[int, int] = (32, 40),
    draws: int = 20,
    varies: bool = True,
    frames_per_step: int = 5,
    n_joints: int | None = None,
) -> None:
    """Run the Randomizer contract on a randomizer built by ``factory``.

    Checks: ``moment`` is one of episode/step/frame, ``probability`` in [0, 1],
    ``training_augmentation`` a bool; ``sample`` returns a JSON-serialisable dict, the same for
    the same generator seed, and (``varies``) not always the same over ``draws`` seeds;
    world randomizers change at least one :class:`WorldKnobs` field, also when given the values
    after a JSON round trip (as read back from an episode record), and ``knobs.reset()``
    restores the defaults; for every one of the ``draws`` the knobs they set stay in range
    (:func:`egoframe.randomization.knob_problems`: finite, friction > 0, torque limit, torque
    scale and position noise >= 0, texture crop in (0, 1], torque values one or one per joint —
    ``n_joints`` when given), as the schedule checks them in a run; frame randomizers return a
    new uint8 frame of the same shape, leave the input untouched, act on one 2-D frame (not
    across frames) and change a textured frame for some draw; the instance pickles and the copy
    draws the same values.

    Frame index: a frame randomizer is told which frame of the control step it transforms
    (``apply_frame(frame, values, index=k)``, k = 0 … ``frames_per_step`` − 1, the way egoframe
    calls it: :func:`~egoframe.interfaces.randomizer.apply_frame_at`). For every index the
    result must be a valid frame, and it must depend only on (frame, values, index): the
    frames of a step are transformed in capture order, then again in reverse and shuffled
    order, and every (index, frame) must give the same pixels each time — a randomizer that
    counts its calls to guess the frame (it cannot know it otherwise) is caught here. A
    randomizer whose ``apply_frame`` takes no ``index`` (written before it existed) is called
    without it.
    """
    from ..config import structure, unstructure

    r = factory()
    assert isinstance(r, Randomizer), f"factory must return a Randomizer, got {type(r).__name__}"
    assert r.moment in _MOMENTS, f"moment must be one of {_MOMENTS}, got {r.moment!r}"
    p = r.probability
    assert isinstance(p, float | int) and 0.0 <= float(p) <= 1.0, f"probability must be in [0, 1], got {p!r}"
    assert isinstance(r.training_augmentation, bool), "training_augmentation must be a bool"

    samples = []
    for s in range(draws):
        v = r.sample(np.random.default_rng(s))
        assert isinstance(v, dict), f"sample() must return a dict, got {type(v).__name__}"
        try:
            text = json.dumps(v, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise AssertionError(f"sample() values are not JSON-serialisable: {v!r} ({exc})") from exc
        assert json.loads(text) == v, f"sample() values change in a JSON round trip: {v!r}"
        again = r.sample(np.random.default_rng(s))
        assert json.dumps(again) == text, f"sample() is not deterministic for one generator seed: {v!r} vs {again!r}"
        samples.append(text)
    if varies:
        assert len(set(samples)) > 1, f"sample() gave the same values for {draws} different seeds: {samples[0]}"

    values = json.loads(samples[0])
    if r.moment in ("episode", "step"):
        from ..randomization import knob_problems

        knobs = WorldKnobs()
        before = _knob_state(knobs)
        r.apply(knobs, values)
        after = _knob_state(knobs)
        assert after != before, f"apply() changed no WorldKnobs field (values {values!r})"
        knobs.reset()
        assert _knob_state(knobs) == before, "knobs.reset() did not restore the defaults after apply()"
        for s, text in enumerate(samples):
            knobs = WorldKnobs()
            r.apply(knobs, json.loads(text))
            problems = knob_problems(knobs, n_joints)
            assert not problems, (
                f"apply() set a knob out of its range for the draw of seed {s} (values {text}): "
                f"{'; '.join(m for _k, m in problems)} — a run stops there"
            )
    else:
        rng = np.random.default_rng(123)
        frame = rng.integers(0, 256, frame_shape, dtype=np.uint8)
        frame[: frame_shape[0] // 2] //= 2  # some structure, and headroom for brightening
        original = frame.copy()
        changed = False
        for text in samples:
            out = r.apply_frame(frame, json.loads(text))
            assert isinstance(out, np.ndarray), f"apply_frame() must return an array, got {type(out).__name__}"
            assert out.dtype == np.uint8, f"apply_frame() must return uint8, got {out.dtype}"
            assert out.shape == frame.shape, f"apply_frame() changed the shape {frame.shape} -> {out.shape}"
            assert np.array_equal(frame, original), "apply_frame() modified its input frame in place"
            changed |= not np.array_equal(out, frame)
        assert changed, "apply_frame() never changed a textured frame"
        # per frame: transforming a frame must not depend on any other frame
        other = rng.integers(0, 256, frame_shape, dtype=np.uint8)
        v0 = json.loads(samples[0])
        a1 = r.apply_frame(frame, v0)
        r.apply_frame(other, v0)
        assert np.array_equal(r.apply_frame(frame, v0), a1), "apply_frame() depends on previously seen frames"
        _check_frame_index(r, rng, frame_shape, [json.loads(t) for t in samples[:3]], frames_per_step)

    try:
        copy = pickle.loads(pickle.dumps(r))
    except Exception as exc:  # noqa: BLE001
        raise AssertionError(f"randomizer does not pickle: {type(exc).__name__}: {exc}") from exc
    assert json.dumps(copy.sample(np.random.default_rng(0))) == samples[0], "an unpickled copy draws different values"
    cfg = getattr(r, "config", None)
    if cfg is not None and attrs.has(type(cfg)):
        back, problems = structure(unstructure(cfg), type(cfg))
        assert not problems and back == cfg, f"config does not round-trip through unstructure/structure: {problems}"


def _check_frame_index(r: Randomizer, rng: np.random.Generator, frame_shape: tuple[int, int], draws: list[dict],
                       frames_per_step: int) -> None:
    """The frame-index part of :func:`check_randomizer` (its docstring)."""
    step = rng.integers(0, 256, (frames_per_step, *frame_shape), dtype=np.uint8)
    step[:, : frame_shape[0] // 2] //= 2
    with_index = takes_frame_index(r)
    for values in draws:
        reference = {}
        for k in range(frames_per_step):  # capture order, as the simulator calls it
            original = step[k].copy()
            try:
                out = apply_frame_at(r, step[k], values, k)
            except Exception as exc:  # noqa: BLE001 - reported with the index
                raise AssertionError(f"apply_frame(frame, {values!r}, index={k}) raised {type(exc).__name__}: {exc}") from exc
            assert isinstance(out, np.ndarray) and out.dtype == np.uint8 and out.shape == step[k].shape, (
                f"apply_frame(index={k}) must return a uint8 frame of shape {step[k].shape}, got "
                f"{getattr(out, 'dtype', type(out).__name__)} {getattr(out, 'shape', '')}"
            )
            assert np.array_equal(step[k], original), f"apply_frame(index={k}) modified its input frame in place"
            reference[k] = out
        for order in (list(range(frames_per_step))[::-1], list(np.random.default_rng(7).permutation(frames_per_step)), [0, 0, 1]):
            for k in order:
                k = int(k) % frames_per_step
                again = apply_frame_at(r, step[k], values, k)
                if not np.array_equal(again, reference[k]):
                    how = "its index" if with_index else "which frame of the step it is"
                    raise AssertionError(
                        f"apply_frame(frame {k} of the step, {values!r}) gives other pixels when the frames come in another order "
                        f"({order}): the result must depend only on the frame, the values and {how} — use the index argument "
                        "(apply_frame(frame, values, index)) instead of counting calls"
                    )


def draw_values(randomizer: Randomizer, extract: Callable[[dict], Any], n: int, seed: int = 0) -> np.ndarray:
    """``n`` draws from one seeded generator, each mapped by ``extract`` to a number or a
    sequence of numbers; returned flattened as float64."""
    rng = np.random.default_rng(seed)
    out = [np.ravel(np.asarray(extract(randomizer.sample(rng)), dtype=np.float64)) for _ in range(n)]
    return np.concatenate(out)


def check_distribution(
    randomizer: Randomizer,
    extract: Callable[[dict], Any],
    dist: Any,
    *,
    n: int = 3000,
    seed: int = 0,
    alpha: float = 1e-3,
    discrete: bool = False,
) -> float:
    """Assert that a randomizer's draws follow ``dist`` (a frozen ``scipy.stats`` distribution).

    Continuous: one-sample Kolmogorov–Smirnov test. Discrete (``dist`` has a finite support
    and a pmf): every draw must lie in the support, then a chi-square goodness-of-fit test on
    the counts. Every draw must also lie inside ``dist``'s support. Fails (AssertionError)
    when the p-value is below ``alpha``; returns the p-value.
    """
    from scipy import stats

    x = draw_values(randomizer, extract, n, seed)
    lo, hi = dist.support()
    assert np.all((x >= lo) & (x <= hi)), (
        f"{randomizer.name or type(randomizer).__name__}: draws outside the support [{lo}, {hi}]: "
        f"min {x.min():.6g}, max {x.max():.6g}"
    )
    if discrete:
        assert np.isfinite(lo) and np.isfinite(hi), "a discrete check needs a finite support"
        assert np.all(x == np.rint(x)), "discrete draws must be whole numbers"
        support = np.arange(int(lo), int(hi) + 1)
        counts = np.array([(x == k).sum() for k in support], dtype=np.float64)
        expected = dist.pmf(support) * len(x)
        keep = expected > 0
        pvalue = float(stats.chisquare(counts[keep], expected[keep] * counts.sum() / expected[keep].sum()).pvalue)
        test = "chi-square"
    else:
        res = stats.kstest(x, dist.cdf)
        pvalue = float(res.pvalue)
        test = "Kolmogorov-Smirnov"
    assert pvalue >= alpha, (
        f"{randomizer.name or type(randomizer).__name__}: {len(x)} draws do not follow {dist.dist.name}"
        f"{dist.args or ''}{dist.kwds or ''} ({test} p = {pvalue:.3g} < {alpha}); "
        f"mean {x.mean():.4g}, std {x.std():.4g}, min {x.min():.4g}, max {x.max():.4g}"
    )
    return pvalue
