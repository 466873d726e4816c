"""The contract suites catch deliberately broken plugins, each with a message that says what is wrong:
a self-model reading privileged data, a task whose reward is NaN for a few motions or points the
wrong way, a texture that seeds the global RNG / has a texel size 1000x off / tiles only at the test
size, a frame randomizer that breaks on some frame of the step (which it is now told)."""

from __future__ import annotations

import math
import random

import attrs
import numpy as np
import pytest

from egoframe.config import field
from egoframe.interfaces import Randomizer, Texture, TextureImage
from egoframe.testing.randomizer import check_randomizer
from egoframe.testing.selfmodel import check_self_model, make_synthetic_dataset
from egoframe.testing.task import check_task
from egoframe.testing.texture import check_texture
from egoframe_tasks.config import TaskConfig
from egoframe_tasks.tasks import Forward


# ------------------------------------------------------------------ self-models
@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_synthetic_dataset(tmp_path_factory.mktemp("teeth") / "data", episodes=10, steps=12, size=16, imu_samples=8)


def _ridge_variants():
    from egoframe_baselines.ridge import RidgeModel

    class ReadsMotionOnline(RidgeModel):
        def observe(self, obs, action):
            self._peek = float(np.asarray(obs.motion)[1])  # the true step motion: a label, not a sensor
            super().observe(obs, action)

    class ReadsPoseQuietly(RidgeModel):  # hides the read behind try/except, so nothing raises
        def observe(self, obs, action):
            try:
                self._peek = float(np.asarray(obs.base_pose)[0])
            except Exception:  # noqa: BLE001
                self._peek = 0.0
            super().observe(obs, action)

        def predict(self, candidates):
            return super().predict(candidates) + 1e-3 * self._peek

    class ReadsMotionSanitised(ReadsPoseQuietly):  # ... and turns NaN into zeros: finite, but different
        def observe(self, obs, action):
            try:
                self._peek = float(np.nan_to_num(np.asarray(obs.motion))[1])
            except Exception:  # noqa: BLE001
                self._peek = 0.0
            RidgeModel.observe(self, obs, action)

    class ReadsLabelsOffline(RidgeModel):
        def predict_rows(self, dataset, rows):
            return super().predict_rows(dataset, rows) + 0.0 * np.asarray(dataset.prev_motion[np.asarray(rows)], np.float64)

    return {
        "online": (ReadsMotionOnline, r"read a privileged field online.*Observation\.motion"),
        "quiet": (ReadsPoseQuietly, r"not finite when the observations' privileged fields .* are NaN"),
        "sanitised": (ReadsMotionSanitised, r"change with the observations' privileged fields"),
        "offline": (ReadsLabelsOffline, r"predict_rows gives non-finite values on a dataset whose privileged arrays"),
    }


def test_a_sound_model_passes(ds):
    from egoframe_baselines.ridge import RidgeConfig, RidgeModel

    check_self_model(lambda: RidgeModel(RidgeConfig(span=1)), lambda: ds)


@pytest.mark.parametrize("kind", ["online", "quiet", "sanitised", "offline"])
def test_a_model_reading_privileged_data_is_caught(ds, kind):
    from egoframe_baselines.ridge import RidgeConfig

    cls, message = _ridge_variants()[kind]
    with pytest.raises(AssertionError, match=message):
        check_self_model(lambda: cls(RidgeConfig(span=1)), lambda: ds)


# ------------------------------------------------------------------ tasks
class NanOnBigTurns(Forward):
    def reward(self, motion, state):
        m = np.asarray(motion, np.float64)
        return super().reward(m, state) + np.where(np.abs(m[:, 5]) > math.pi / 2, np.nan, 0.0)


class NanWhenWoundUp(Forward):
    def reward(self, motion, state):
        return super().reward(motion, state) + (np.nan if abs(state.yaw) > 50 else 0.0)


class StandsStillClaims(Forward):  # claims "stand still" but rewards walking forward
    reward_signs = {"dx": 0.0, "dy": 0.0}
    score_signs = {"y": 0.0}


class ScoreBackwards(Forward):
    def score(self, x, y, yaw):
        return -super().score(x, y, yaw)


class FirstPoseForAll(Forward):  # declares vectorised_state but reads one pose for every row
    def reward(self, motion, state):
        m = np.asarray(motion, np.float64)
        yaw = float(np.ravel(state.yaw)[0])
        return 2.0 * m[:, 1] - np.abs(m[:, 0]) - 0.5 * np.abs(yaw + m[:, 5])


class Undeclared(Forward):
    reward_signs = None
    score_signs = None


class ClipsInPlace(Forward):  # scores right, but clips the planner's motion array while at it
    def reward(self, motion, state):
        np.clip(motion, -0.01, 0.01, out=motion)
        return super().reward(motion, state)


class RewardCountsCalls(Forward):  # the reward drifts with a hidden call counter
    calls = 0

    def reward(self, motion, state):
        self.calls += 1
        return super().reward(motion, state) + 0.001 * self.calls


class ArrivedOnceItMoves(Forward):  # "arrived" everywhere but exactly at the start
    def arrived(self, state):
        return bool(state.x != 0 or state.y != 0 or state.yaw != 0)


class Unpicklable(Forward):
    def __init__(self, config):
        super().__init__(config)
        self.hook = lambda: None


def test_a_reward_nan_only_for_large_turns_is_caught():
    with pytest.raises(AssertionError, match=r"reward is nan for the motion dyaw = \+3\.14 .* must be finite for every motion"):
        check_task(lambda: NanOnBigTurns(TaskConfig()))


def test_a_reward_nan_only_far_from_the_start_is_caught():
    with pytest.raises(AssertionError, match=r"reward is nan for the motion zeros .* from TaskState\(x=1000\.0"):
        check_task(lambda: NanWhenWoundUp(TaskConfig()))


def test_the_declared_direction_is_checked_generically():
    with pytest.raises(AssertionError, match=r"a step along dy \(declared sign 0\) should lower the reward either way.*does not penalise"):
        check_task(lambda: StandsStillClaims(TaskConfig()))
    with pytest.raises(AssertionError, match=r"the score should grow with y .* does not increase with progress"):
        check_task(lambda: ScoreBackwards(TaskConfig()))
    with pytest.warns(UserWarning, match="declares no reward_signs"):
        check_task(lambda: Undeclared(TaskConfig()))
    check_task(lambda: Forward(TaskConfig()))  # the built-in declares its direction and passes


def test_a_reward_that_edits_its_input_drifts_with_calls_or_does_not_pickle_is_caught():
    with pytest.raises(AssertionError, match="changed its motion argument in place"):
        check_task(lambda: ClipsInPlace(TaskConfig()))
    with pytest.raises(AssertionError, match="another value for the same motions on a second call"):
        check_task(lambda: RewardCountsCalls(TaskConfig()))
    with pytest.raises(AssertionError, match="does not pickle"):
        check_task(lambda: Unpicklable(TaskConfig()))
    with pytest.raises(AssertionError, match="a step's wobble from the start"):
        check_task(lambda: ArrivedOnceItMoves(TaskConfig()))


def test_a_task_that_claims_a_vectorised_state_but_reads_one_pose_is_caught():
    with pytest.raises(AssertionError, match=r"vectorised_state: the reward of the motion .* must read row i's pose"):
        check_task(lambda: FirstPoseForAll(TaskConfig()))
    FirstPoseForAll.vectorised_state = False
    try:
        check_task(lambda: FirstPoseForAll(TaskConfig()))  # without the claim, planning calls it row by row: sound
    finally:
        del FirstPoseForAll.vectorised_state


# ------------------------------------------------------------------ textures
@attrs.frozen
class WaveConfig:
    size: int = field(64, "tile side in texels", ge=8, le=4096)
    texel_size: float = field(0.01, "metres per texel", gt=0)


class Waves(Texture):
    """Smooth waves whose period is the tile: seamless at every size."""

    period_texels: int | None = None  # None: the tile side
    texel_scale = 1.0

    def __init__(self, config: WaveConfig | None = None):
        self.config = config or WaveConfig()

    def _phase(self, seed: int) -> float:
        return 0.1 * seed

    def generate(self, seed: int) -> TextureImage:
        n = self.config.size
        period = self.period_texels or n
        phase = self._phase(seed)
        x = np.arange(n)
        img = 128 + 50 * np.cos(2 * np.pi * x / period + phase)[None, :] + 50 * np.cos(2 * np.pi * x / period + 2 * phase)[:, None]
        return TextureImage(np.clip(img, 0, 255).astype(np.uint8), self.config.texel_size * self.texel_scale)


def test_a_sound_texture_passes():
    check_texture(Waves)


class SeedsGlobal(Waves):
    def _phase(self, seed):
        np.random.seed(seed)  # deterministic itself, but it resets everyone else's numbers
        return float(np.random.uniform(0, 1))


class DrawsStdlib(Waves):
    def _phase(self, seed):
        return random.random()


class Millimetres(Waves):
    texel_scale = 1000.0  # 10 "m" per texel: millimetres written as metres


class Fixed64(Waves):
    period_texels = 64  # hard-coded: wraps at size 64 only


@attrs.frozen
class TinyConfig:
    size: int = field(32, "tile side in texels", ge=8, le=4096)
    texel_size: float = field(0.005, "metres per texel", gt=0)


class Tiny(Waves):
    def __init__(self, config=None):
        self.config = config or TinyConfig()


def test_a_texture_that_seeds_the_global_rng_is_caught():
    state = np.random.get_state()
    with pytest.raises(AssertionError, match=r"seeded or drew from the global random generator numpy\.random"):
        check_texture(SeedsGlobal)
    after = np.random.get_state()
    assert np.array_equal(state[1], after[1]) and state[2] == after[2]  # the suite put the global state back
    with pytest.raises(AssertionError, match=r"global random generator random"):
        check_texture(DrawsStdlib)


def test_a_texel_size_1000x_off_is_caught():
    with pytest.raises(AssertionError, match=r"texel_size 10\.0 m per texel is outside the plausible range"):
        check_texture(Millimetres)


def test_a_texture_that_tiles_only_at_the_test_size_is_caught():
    check_texture(Fixed64, tileable=False)  # everything else is fine
    with pytest.raises(AssertionError, match=r"tiles at its test size \(64×64\) but not at size 97.*not seamless"):
        check_texture(Fixed64)


def test_a_small_default_tile_is_warned_about():
    with pytest.warns(UserWarning, match=r"the default tile is only 0\.16 m across"):
        check_texture(Tiny)


# ------------------------------------------------------------------ frame randomizers
class _FrameBase(Randomizer):
    moment = "frame"
    probability = 1.0

    def sample(self, rng):
        return {"gains": [float(g) for g in rng.uniform(0.5, 1.5, 4)]}


class FourFrameFlicker(_FrameBase):  # written for a 4-frame camera: one gain per frame
    def apply_frame(self, frame, values, index=None):
        g = values["gains"][0 if index is None else index]
        return np.clip(frame.astype(np.float32) * g, 0, 255).astype(np.uint8)


class CountsCalls(_FrameBase):
    def __init__(self):
        self._calls = 0

    def apply_frame(self, frame, values):  # old signature: it cannot know the frame, so it guesses
        k = self._calls % 5
        self._calls += 1
        return np.clip(frame.astype(np.float32) * values["gains"][k % 4], 0, 255).astype(np.uint8)


def test_a_frame_randomizer_gets_the_index_and_breaks_on_frame_4():
    check_randomizer(FourFrameFlicker, frames_per_step=4)
    with pytest.raises(AssertionError, match=r"apply_frame\(frame, .*, index=4\) raised IndexError"):
        check_randomizer(FourFrameFlicker)  # the simulator's 5 frames


def test_a_frame_randomizer_that_counts_calls_to_guess_the_frame_is_caught():
    with pytest.raises(AssertionError, match=r"depends on previously seen frames|other pixels when the frames come in another order"):
        check_randomizer(CountsCalls)


def test_egoframe_passes_the_frame_index_to_randomizers_that_take_it():
    from egoframe.interfaces.randomizer import apply_frame_at
    from egoframe.randomization import RandomizationSchedule
    from tests.fakes import FakeBrightness, FakeSimConfig, FakeSimulator

    seen = []

    class Records(_FrameBase):
        def apply_frame(self, frame, values, index=None):
            seen.append(index)
            return frame.copy()

    sim = FakeSimulator(FakeSimConfig(frames_per_step=3))
    old_style = FakeBrightness()  # apply_frame(frame, values): still called, without an index
    old_style.probability = 1.0
    schedule = RandomizationSchedule(sim, [Records(), old_style])
    schedule.begin_episode(0)
    sim.reset(0)
    seen.clear()
    sim.step(np.zeros(12))
    assert seen == [0, 1, 2]
    assert apply_frame_at(old_style, np.full((4, 4), 10, np.uint8), {"factor": 2.0}, 3).tolist() == [[20] * 4] * 4


# ---------------------------------------------------------------- simulators


try:
    from egoframe_dart.simulator import DartSimulator
except ImportError:  # dartpy missing: the test below skips
    DartSimulator = object


class SpawnPose(DartSimulator):  # module level: the suite pickles it
    def reset(self, seed):
        obs = super().reset(seed)
        return attrs.evolve(obs, base_pose=obs.base_pose + np.array([0, 0, 0.002, 0, 0, 0, 0]))


def test_a_reset_pose_from_before_settling_is_caught():
    """The bug the dart simulator had: reset() reported the spawn pose, not the settled one, so
    the first step's motion did not match the poses either side of it."""
    pytest.importorskip("dartpy")
    from egoframe.testing.simulator import check_simulator
    from egoframe_dart.config import CameraConfig, DartConfig

    cfg = DartConfig(camera=CameraConfig(width=16, height=16), settle_substeps=30)
    check_simulator(lambda: DartSimulator(cfg), steps=2)
    with pytest.raises(AssertionError, match="before settling"):
        check_simulator(lambda: SpawnPose(cfg), steps=2)


# ------------------------------------------------------------------ plan precision
def test_a_plan_precision_that_changes_the_predictions_is_caught(ds):
    pytest.importorskip("torch")
    from egoframe_baselines.config import ActionOnlyConfig
    from egoframe_baselines.model import ActionOnlyModel

    from egoframe.testing.selfmodel import check_plan_precision

    class WrongLowPrecision(ActionOnlyModel):  # its "bf16" path scales the batch: something else entirely
        def predict(self, candidates):
            out = super().predict(candidates)
            return out * 1.5 if len(candidates) > 1 and getattr(self, "_low", False) else out

        def set_plan_precision(self, precision):
            super().set_plan_precision(precision)
            self._low = precision == "bf16"

    from egoframe.dataset import split_by_episode

    split = split_by_episode(ds, val_fraction=0.2, test_fraction=0.2, seed=0)
    ep = int(np.asarray(ds.episode)[split.test[0]])
    for cls in (WrongLowPrecision, ActionOnlyModel):
        m = cls(ActionOnlyConfig(max_epochs=2))
        m.fit(ds, split.train, split.val, seed=0)
        if cls is WrongLowPrecision:
            with pytest.raises(AssertionError, match="under plan precision bf16 differs from float32"):
                check_plan_precision(m, ds, ep, seed=0)
        else:
            check_plan_precision(m, ds, ep, seed=0)  # the sound model passes


# ------------------------------------------------------------------ randomizer knobs
class _SetsKnob(Randomizer):  # module level: the suite pickles it
    moment = "episode"

    def __init__(self, knob="friction", value=0.7):
        self.knob, self.value = knob, value

    def sample(self, rng):
        return {"u": float(rng.uniform(0.5, 1.0))}

    def apply(self, knobs, values):
        setattr(knobs, self.knob, self.value)


@pytest.mark.parametrize(("knob", "value"), [("friction", math.nan), ("friction", -1.0), ("torque_scale", -1.0)])
def test_a_randomizer_that_sets_a_knob_out_of_range_is_caught(knob, value):
    check_randomizer(_SetsKnob)  # a sound one passes
    with pytest.raises(AssertionError, match=rf"set a knob out of its range .*knobs\.{knob} = {value}"):
        check_randomizer(lambda: _SetsKnob(knob, value))


# ------------------------------------------------------------------ self-models: online path, inputs, pickling
def _online_variants():
    from egoframe_baselines.ridge import RidgeModel

    class NanOnline(RidgeModel):  # offline fine, online always NaN: broken, but it reads no label
        def predict(self, candidates):
            return np.full_like(np.asarray(super().predict(candidates), np.float64), np.nan)

        def predict_span(self, candidates):
            return np.full_like(np.asarray(super().predict_span(candidates), np.float64), np.nan)

    class ZeroesCandidates(RidgeModel):  # "normalises" the planner's candidates in place
        def predict(self, candidates):
            out = super().predict(candidates)
            candidates[...] = 0
            return out

    class ClipsActionInObserve(RidgeModel):
        def observe(self, obs, action):
            np.clip(action, -0.5, 0.5, out=action)
            super().observe(obs, action)

    return NanOnline, ZeroesCandidates, ClipsActionInObserve


def test_a_model_whose_online_predictions_are_nan_is_told_so_not_blamed_for_labels(ds):
    from egoframe_baselines.ridge import RidgeConfig

    nan_online, _, _ = _online_variants()
    with pytest.raises(AssertionError, match=r"online predict\(\) gave non-finite values at 12 of 12 steps") as err:
        check_self_model(lambda: nan_online(RidgeConfig(span=1)), lambda: ds)
    assert "privileged fields never read" in str(err.value) and "reads them" not in str(err.value)


def test_a_model_that_modifies_its_input_is_told_it_must_not(ds):
    from egoframe_baselines.ridge import RidgeConfig

    _, zeroes, clips = _online_variants()
    with pytest.raises(AssertionError, match=r"predict\(candidates\) modified its input array in place .*must not modify its input"):
        check_self_model(lambda: zeroes(RidgeConfig(span=1)), lambda: ds)
    with pytest.raises(AssertionError, match=r"observe\(observation, action\) modified its input array in place"):
        check_self_model(lambda: clips(RidgeConfig(span=1)), lambda: ds)


def test_a_model_need_not_pickle_only_its_checkpoint_must_carry_it(ds):
    """egoframe never pickles a self-model (executor jobs carry world specs, gaits and tasks; a
    trained model travels as a checkpoint), so the suite does not demand it: a model holding a
    lambda passes, as long as save → load restores it (check_checkpoints)."""
    import pickle

    from egoframe_baselines.ridge import RidgeConfig, RidgeModel

    class HoldsALambda(RidgeModel):
        def __init__(self, config):
            super().__init__(config)
            self._scale = lambda x: x

    with pytest.raises(Exception):  # noqa: B017,PT011 - whatever pickle raises for a local class / lambda
        pickle.dumps(HoldsALambda(RidgeConfig(span=1)))
    check_self_model(lambda: HoldsALambda(RidgeConfig(span=1)), lambda: ds)


# ------------------------------------------------------------------ tasks: the reward's type
class RewardAsList(Forward):
    def reward(self, motion, state):
        return super().reward(motion, state).tolist()


class RewardAsInts(Forward):
    def reward(self, motion, state):
        return np.round(1000 * super().reward(motion, state)).astype(np.int64)


def test_a_reward_that_is_not_a_float_array_is_caught():
    with pytest.raises(AssertionError, match=r"reward returned a list for 17 motions .*not a numpy array.*shape \(N,\)"):
        check_task(lambda: RewardAsList(TaskConfig()))
    with pytest.raises(AssertionError, match=r"reward returned an array of int64 .*returns floats"):
        check_task(lambda: RewardAsInts(TaskConfig()))


# ------------------------------------------------------------------ textures: the world checks what generate() gives
_BAD_IMAGES = {
    "float": (lambda img: TextureImage(img.pixels / 255.0, img.texel_size), r"pixels must be uint8 .*got float64"),
    "rgba": (lambda img: TextureImage(np.dstack([img.pixels] * 4), img.texel_size), r"\(H, W, 3\) RGB, got \(64, 64, 4\)"),
    "one texel": (lambda img: TextureImage(img.pixels[:1, :1], img.texel_size), r"pixels too small: \(1, 1\)"),
    "nan texel": (lambda img: TextureImage(img.pixels, math.nan), r"texel_size must be a positive number of metres, got nan"),
    "huge texel": (lambda img: TextureImage(img.pixels, 1e9), r"texel_size 1000000000\.0 m per texel is outside the plausible range"),
    "not an image": (lambda img: img.pixels, r"must return a TextureImage, got ndarray"),
}


class BrokenImage(Waves):
    def __init__(self, config=None, breaks=None):
        super().__init__(config)
        self.breaks = breaks

    def generate(self, seed):
        return _BAD_IMAGES[self.breaks][0](super().generate(seed))


@pytest.mark.parametrize("breaks", sorted(_BAD_IMAGES))
def test_the_world_refuses_a_texture_image_the_contract_refuses(breaks):
    from egoframe.errors import PluginError
    from egoframe.world import BuiltSpec, World, WorldSpec

    from tests.fakes import FakeSimConfig

    message = _BAD_IMAGES[breaks][1]
    with pytest.raises(AssertionError, match=message):  # the contract suite ...
        check_texture(lambda: BrokenImage(breaks=breaks))
    sim = BuiltSpec("simulator", "fake", "fake", "tests.fakes:FakeSimulator", FakeSimConfig())

    def spec(factory):
        return WorldSpec(sim, (BuiltSpec("texture", "waves", "waves#2", factory, WaveConfig()),))

    World(spec(Waves)).use_texture("waves#2", 3)  # a sound texture goes through
    world = World(spec(lambda cfg: BrokenImage(cfg, breaks)))
    with pytest.raises(PluginError, match=r"texture 'waves#2' \(plugin 'waves'\).*generate\(3\) returned an unusable image: .*" + message):
        world.use_texture("waves#2", 3)  # ... and the world, with the same rule, before any simulator renders it
    assert world.sim._texture is None
