"""The optional abilities of a self-model, declared on the interface and checked by the kit.

``SelfModel.supports(ability)`` answers for the built-ins as their configuration says; an
ability's method on a model without it raises ``AbilityNotSupported`` (an AttributeError, so
``hasattr`` is False); and ``check_self_model`` catches deliberately broken models — each
declares an ability and does not honour it — with a message that says what is wrong.
"""

from __future__ import annotations

import numpy as np
import pytest

from egoframe.errors import ConfigError
from egoframe.interfaces.selfmodel import ABILITIES, AbilityNotSupported, SelfModel, implements
from egoframe.testing.selfmodel import check_self_model, make_synthetic_dataset
from egoframe_baselines.ridge import RidgeConfig, RidgeModel


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_synthetic_dataset(tmp_path_factory.mktemp("abilities") / "data", episodes=10, steps=12, size=16, imu_samples=8)


@pytest.fixture(scope="module")
def ground_ds(tmp_path_factory):
    return make_synthetic_dataset(tmp_path_factory.mktemp("abilities_ground") / "data", episodes=10, steps=12, size=16, imu_samples=8,
                                  ground=True)


# ------------------------------------------------------------------ declarations
def test_every_ability_is_documented_and_unknown_names_are_refused():
    assert set(ABILITIES) == {"set_base", "fine_tune", "span", "training_augmentation", "memory", "plan_precision", "offline_only"}
    for name in ("set_base", "fine_tune", "set_training_augmentation", "set_plan_precision"):
        assert getattr(SelfModel, name).__doc__, name  # the placeholder documents the method
    with pytest.raises(ValueError, match="unknown self-model ability 'fly'"):
        RidgeModel(RidgeConfig()).supports("fly")


def test_a_model_without_an_ability_says_so():
    m = RidgeModel(RidgeConfig(span=1))
    assert m.abilities() == ()
    assert not hasattr(m, "fine_tune") and not hasattr(m, "set_base") and not hasattr(m, "set_training_augmentation")
    with pytest.raises(AbilityNotSupported, match=r"RidgeModel does not support the optional ability 'fine_tune' .*supports\('fine_tune'\) is False"):
        m.fine_tune
    assert isinstance(AbilityNotSupported("x"), AttributeError)
    assert RidgeModel(RidgeConfig(span=3)).abilities() == ("span",)


def test_the_built_in_torch_models_declare_what_their_configuration_gives():
    pytest.importorskip("torch")
    from egoframe_baselines.config import ActionOnlyConfig, ImuEkfConfig
    from egoframe_baselines.model import ActionOnlyModel, FrictionOracleImuModel, FrictionOracleModel
    from egoframe_cnn.config import CnnConfig, CnnImuConfig
    from egoframe_cnn.model import CnnImuModel, CnnModel

    cases = {
        "action_only": (ActionOnlyModel(ActionOnlyConfig()), ("fine_tune", "span", "plan_precision")),
        "action_only span 1": (ActionOnlyModel(ActionOnlyConfig(span=1)), ("fine_tune", "plan_precision")),
        "friction_oracle": (FrictionOracleModel(ActionOnlyConfig()), ("fine_tune", "span", "offline_only")),
        "friction_oracle_imu": (FrictionOracleImuModel(ImuEkfConfig()), ("fine_tune", "span", "offline_only")),
        "cnn (residual on action_only)": (CnnModel(CnnConfig()), ("set_base", "fine_tune", "span", "training_augmentation", "plan_precision")),
        "cnn standalone": (CnnModel(CnnConfig(base=None)), ("fine_tune", "span", "training_augmentation", "plan_precision")),
        "cnn augment: false": (CnnModel(CnnConfig(base=None, augment=False)), ("fine_tune", "span", "plan_precision")),
        "cnn memory": (CnnModel(CnnConfig(base=None, memory=(4, 8))), ("fine_tune", "span", "training_augmentation", "memory", "plan_precision")),
        "cnn shuffled frames": (CnnModel(CnnConfig(base=None, frames="shuffled")), ("fine_tune", "span", "training_augmentation", "offline_only")),
        "cnn_imu": (CnnImuModel(CnnImuConfig()), ("set_base", "fine_tune", "span", "training_augmentation", "plan_precision")),
    }
    for label, (model, abilities) in cases.items():
        assert model.abilities() == abilities, label
    assert FrictionOracleModel(ActionOnlyConfig()).uses_ground and CnnModel(CnnConfig()).uses_frames
    assert implements(ActionOnlyModel, "fine_tune") and not implements(RidgeModel, "fine_tune")
    with pytest.raises(ConfigError, match="not a residual model; it takes no base model"):
        ActionOnlyModel(ActionOnlyConfig()).set_base(RidgeModel(RidgeConfig()))


# ------------------------------------------------------------------ broken models (ridge: fast)
class FineTuneIgnored(RidgeModel):
    """Declares fine_tune (implements it) but changes nothing."""

    def fine_tune(self, dataset, train_rows, val_rows, **kw):
        return {"method": "nothing"}


class FineTuneRuins(RidgeModel):
    def fine_tune(self, dataset, train_rows, val_rows, **kw):
        self.b = self.b + 50.0  # finite, but far off
        return {"method": "ruin"}


class FineTuneNotSaved(RidgeModel):
    """Fine-tuning changes a correction that save() does not write."""

    def fine_tune(self, dataset, train_rows, val_rows, **kw):
        self._delta = 1e-4
        return {"method": "shadow"}

    def predict_rows(self, dataset, rows):
        return super().predict_rows(dataset, rows) + getattr(self, "_delta", 0.0)


class SpanWrongShape(RidgeModel):
    def predict_span_rows(self, dataset, rows):
        return self._rows_outputs(dataset, rows)  # both halves, (n, 12)


class SpanIsNextStep(RidgeModel):
    def predict_span_rows(self, dataset, rows):
        return self.predict_rows(dataset, rows)

    def predict_span(self, candidates):
        return self.predict(candidates)


class SpanOnlineWrongShape(RidgeModel):
    def predict_span(self, candidates):
        return self._outputs(candidates)  # (N, 12)


class OfflineOnlyButObserves(RidgeModel):
    offline_only = True


class OfflineOnlyUnclear(RidgeModel):
    offline_only = True

    def observe(self, obs, action):
        raise RuntimeError("cannot do that")


class GroundUndeclared(RidgeModel):
    uses_ground = True
    offline_only = False


class ReadsGroundSecretly(RidgeModel):
    """Reads the privileged friction under the feet without declaring uses_ground."""

    def predict_rows(self, dataset, rows):
        mu = np.asarray(dataset.foot_friction[np.asarray(dataset.row_obs[np.asarray(rows)])], np.float64)
        return super().predict_rows(dataset, rows) + 0.0 * mu[:, :1]


class MemoryIgnored(RidgeModel):
    memory = (2,)


class MemoryTooLong(RidgeModel):
    """Declares memory (1,) but uses the episode's first frame at every step (offline and online alike)."""

    memory = (1,)

    def _first_value(self, dataset, rows):
        ep = np.asarray(dataset.obs_episode)
        obs = np.asarray(dataset.row_obs[np.asarray(rows)], np.int64)
        first = np.array([np.flatnonzero(ep == ep[o])[0] for o in obs])
        return np.array([float(np.asarray(dataset.frames[i, -1], np.float64).mean()) for i in first]) / 255.0

    def predict_rows(self, dataset, rows):
        out = super().predict_rows(dataset, rows)
        out[:, 0] += 1e-3 * self._first_value(dataset, rows)
        return out

    def start_episode(self):
        super().start_episode()
        self._first = None

    def observe(self, obs, action):
        if self._first is None:
            self._first = float(np.asarray(obs.frames[-1], np.float64).mean()) / 255.0
        super().observe(obs, action)

    def predict(self, candidates):
        out = super().predict(candidates)
        out[:, 0] += 1e-3 * self._first
        return out


class DeclaresUnimplemented(RidgeModel):
    def supports(self, ability):
        return True if ability == "fine_tune" else super().supports(ability)


class SupportsAnything(RidgeModel):
    def supports(self, ability):
        return False


RIDGE_BROKEN = {
    "fine_tune ignored": (FineTuneIgnored, 3, "plain", r"declares fine_tune but fine-tuning on \d+ rows for 5 epochs left every prediction unchanged"),
    "fine_tune ruins": (FineTuneRuins, 3, "plain", r"fine-tuning made the predictions on its own training rows much worse"),
    "fine_tune not saved": (FineTuneNotSaved, 3, "plain", r"save → load after fine-tuning lost the fine-tuned state"),
    "span wrong shape": (SpanWrongShape, 3, "plain", r"predict_span_rows shape \(\d+, 12\), expected \(\d+, 6\).*declares span 3"),
    "span is next step": (SpanIsNextStep, 3, "plain", r"declares span 3 but its span predictions equal its next-step predictions"),
    "span online wrong shape": (SpanOnlineWrongShape, 3, "plain", r"predict_span shape \(7, 12\), expected \(7, 6\)"),
    "offline_only observes": (OfflineOnlyButObserves, 1, "plain", r"declares offline_only but observe\(\) accepted an observation"),
    "offline_only unclear": (OfflineOnlyUnclear, 1, "plain", r"does not say the model is offline-only: RuntimeError: cannot do that"),
    "ground undeclared": (GroundUndeclared, 1, "ground", r"reads the privileged ground under the feet \(uses_ground\) but does not declare offline_only"),
    "reads ground secretly": (ReadsGroundSecretly, 1, "ground", r"non-finite values on a dataset whose privileged arrays \(.*foot_friction.*must declare uses_ground"),
    "memory ignored": (MemoryIgnored, 1, "plain", r"declares memory \(2,\) but its prediction at step 1 does not change .* memory frames are ignored"),
    "memory too long": (MemoryTooLong, 1, "plain", r"declares memory \(1,\), yet its prediction at step 2 changes .* remembers more than it declares"),
    "declared, not implemented": (DeclaresUnimplemented, 1, "plain", r"declares the ability 'fine_tune' but does not implement fine_tune\(\)"),
    "supports anything": (SupportsAnything, 1, "plain", r"accepted an unknown ability name"),
}


@pytest.mark.parametrize("kind", list(RIDGE_BROKEN))
def test_a_model_that_does_not_honour_a_declared_ability_is_caught(kind, ds, ground_ds):
    cls, span, data, message = RIDGE_BROKEN[kind]
    dataset = ground_ds if data == "ground" else ds
    with pytest.raises(AssertionError, match=message):
        check_self_model(lambda: cls(RidgeConfig(span=span)), lambda: dataset)


def test_sound_ridge_models_pass_with_their_declared_abilities(ds, ground_ds):
    assert check_self_model(lambda: RidgeModel(RidgeConfig(span=3)), lambda: ds)["abilities"] == ("span",)
    assert check_self_model(lambda: RidgeModel(RidgeConfig(span=1)), lambda: ground_ds)["abilities"] == ()


# ------------------------------------------------------------------ broken torch models
TINY16 = {"input_size": 16, "channels": (4, 8, 8, 16), "pair_dim": 32, "emb_dim": 32, "max_seconds": None}


@pytest.fixture(scope="module")
def base_checkpoint(ds, tmp_path_factory):
    pytest.importorskip("torch")
    from egoframe.dataset import split_by_episode
    from egoframe_baselines.config import ActionOnlyConfig
    from egoframe_baselines.model import ActionOnlyModel

    split = split_by_episode(ds, val_fraction=0.2, test_fraction=0.2, seed=0)
    m = ActionOnlyModel(ActionOnlyConfig(max_epochs=10))
    m.fit(ds, split.train, split.val, seed=0)
    m.name = "action_only"
    path = tmp_path_factory.mktemp("base") / "base.pt"
    m.save(path)
    return path


def _cnn_classes():
    import torch

    from egoframe_cnn.model import CnnModel

    class ThawsBase(CnnModel):
        """Changes its base while fitting (the base must stay frozen)."""

        def fit(self, dataset, train_rows, val_rows, **kw):
            with torch.no_grad():
                for p in self.base.net.parameters():
                    p.add_(0.01)
            return super().fit(dataset, train_rows, val_rows, **kw)

    class AugmentationIgnored(CnnModel):
        def set_training_augmentation(self, randomizers):
            self.augmentation = []

    class AugmentsAtPrediction(CnnModel):
        def _read_frames(self, dataset, rows):
            return self._augment(super()._read_frames(dataset, rows), np.random.default_rng(0))

    return ThawsBase, AugmentationIgnored, AugmentsAtPrediction


@pytest.mark.usefixtures("one_torch_thread")
def test_a_residual_given_no_base_is_caught(ds):
    pytest.importorskip("torch")
    from egoframe_cnn.config import CnnConfig
    from egoframe_cnn.model import CnnModel

    with pytest.raises(AssertionError, match=r"declares set_base \(a residual model\) but has no base: the factory .* must call set_base"):
        check_self_model(lambda: CnnModel(CnnConfig(max_epochs=3, **TINY16)), lambda: ds)


@pytest.mark.usefixtures("one_torch_thread")
def test_a_residual_that_changes_its_base_is_caught(ds, base_checkpoint):
    from egoframe_baselines.model import ActionOnlyModel
    from egoframe_cnn.config import CnnConfig

    ThawsBase, _, _ = _cnn_classes()

    def factory():
        m = ThawsBase(CnnConfig(max_epochs=3, lr=3e-3, **TINY16))
        m.set_base(ActionOnlyModel.load(base_checkpoint))
        return m

    with pytest.raises(AssertionError, match=r"changed its base model's predictions .* a residual's base must stay frozen"):
        check_self_model(factory, lambda: ds)


@pytest.mark.usefixtures("one_torch_thread")
@pytest.mark.parametrize("kind, message", [
    ("ignored", r"declares training_augmentation but never applied the randomizer to a training frame"),
    ("at prediction", r"applied its training augmentation at prediction time"),
])
def test_a_visual_model_that_mishandles_training_augmentation_is_caught(kind, message, ds):
    pytest.importorskip("torch")
    from egoframe_cnn.config import CnnConfig

    _, AugmentationIgnored, AugmentsAtPrediction = _cnn_classes()
    cls = AugmentationIgnored if kind == "ignored" else AugmentsAtPrediction
    with pytest.raises(AssertionError, match=message):
        check_self_model(lambda: cls(CnnConfig(max_epochs=4, lr=3e-3, **{**TINY16, "base": None})), lambda: ds)
