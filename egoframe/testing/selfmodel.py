"""Contract suite for :class:`egoframe.interfaces.SelfModel` plugins, and a synthetic dataset.

Use from pytest::

    from egoframe.testing.selfmodel import check_self_model, make_synthetic_dataset

    def test_my_model(tmp_path):
        ds = make_synthetic_dataset(tmp_path / "data")
        check_self_model(lambda: MyModel(MyConfig(...)), lambda: ds)

``check_self_model`` runs, in order (each ``check_*`` function documents its check):

* :func:`check_declarations` — the optional abilities (:data:`egoframe.interfaces.selfmodel.ABILITIES`)
  are declared consistently: ``supports()`` answers every name, a declared method ability is
  implemented, ``span`` >= 1, a ``uses_ground`` model is ``offline_only``;
* :func:`check_fit` — fitting on tiny data lowers the validation loss;
* :func:`check_predictions` — predictions have shape (N, 6), are finite and in physical units;
* :func:`check_span` — ``predict_span_rows`` has the right shape and is finite; it equals
  ``predict_rows`` for a span-1 model and is not just the next-step prediction for a model
  declaring ``span``;
* :func:`check_online` (not for an ``offline_only`` model) — online predictions are finite
  (checked before the privileged fields: a model never finite online is broken, not reading
  labels); the privileged fields online (below); offline ``predict_rows`` agrees with the
  online ``observe``/``predict`` path along an episode; a batch of N candidates equals N single
  calls (1e-5); the same for the span. Every ``observe``/``predict``/``predict_span`` call of
  the suite gets read-only arrays: a model that writes to its input fails with a message saying
  it must not (the planner executes the candidate it scored best from the array it scored);
* :func:`check_memory` (a model declaring ``memory``) — the memory frames change the
  predictions they should, and no others;
* :func:`check_plan_precision` (a model declaring ``plan_precision``, online) — batches of
  candidates under ``bf16`` stay close to the float32 ones (5 % of the candidates' spread in the median),
  one-row predictions stay float32, and ``fp32`` restores the float32 predictions exactly;
* :func:`check_offline_only` (a model declaring ``offline_only``) — ``observe`` refuses with a
  message saying the model is offline-only;
* :func:`check_privileged_arrays` — offline, the privileged arrays do not matter (below);
* :func:`check_checkpoints` — save → load gives identical predictions; a corrupt checkpoint
  raises :class:`~egoframe.errors.ArtifactError`; loading a checkpoint never unpickles code;
* :func:`check_set_base` (``set_base``) — the base stays frozen and travels in the checkpoint;
* :func:`check_fine_tune` (``fine_tune``) — fine-tuning on a few rows changes the predictions,
  keeps them finite and not much worse, and the result survives save → load;
* :func:`check_training_augmentation` (``training_augmentation``) — a frame randomizer given to
  the model is applied to training frames only and changes the fitted model.

**Not checked: pickling.** egoframe never pickles a self-model: executor jobs carry world specs,
gaits, tasks and the odometry, and a trained model reaches another stage or process only as a
checkpoint (``save`` → ``load``, which never unpickles: :func:`check_checkpoints`). A model may
hold unpicklable state (a lambda, a lock, an open file) as long as its checkpoint carries what
it needs.

**Privileged data** (a model reads only what the robot senses — frames, IMU, joint positions —
and the actions; never the true pose or motion): the online path is run three times along
the same episode — (1) with observations whose ``base_pose`` and ``motion`` *raise* when read
(:class:`~egoframe.control.SensedObservation`, what the control loop hands a model), (2) with
those fields set to NaN, (3) with the true values (the "normal path"). A model that reads them
fails (1) with a message naming the field, or gives different (or NaN) predictions in (2) than
in (3); (3) must also agree with ``predict_rows``. Offline, ``predict_rows`` on a copy of the
dataset whose privileged arrays (``pose``, ``motion``, ``prev_motion``, and the ground under
the feet unless the model declares ``uses_ground``) are NaN must give the same finite
predictions as on the dataset itself.
"""

from __future__ import annotations

import pickle
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..dataset import Dataset, DatasetWriter, split_by_episode
from ..errors import ArtifactError
from ..records import EpisodeRecord, Observation

_CANARY = {"called": False}


def _canary(*_args):
    _CANARY["called"] = True
    return {}


class _Evil:
    def __reduce__(self):
        return (_canary, ("pwned",))


# --------------------------------------------------------------------------- data
def make_synthetic_dataset(
    path: Path,
    *,
    episodes: int = 24,
    steps: int = 30,
    size: int = 32,
    n_frames: int = 5,
    imu_samples: int = 12,
    textures: tuple[str, ...] = ("synth_a", "synth_b"),
    seed: int = 0,
    ground: bool = False,
) -> Dataset:
    """A small dataset of fake observations whose frames shift with the body's motion.

    Motion of step t: ``m_t = A·a_t + 0.6·m_{t−1} + noise`` (a stand-in for body dynamics),
    so the context step's motion — visible as the shift between its frames and in its IMU
    samples — helps predict the next. Frames are crops of a smooth random texture moving
    with the accumulated displacement; the IMU reads rates and velocities plus gravity.

    ``ground=True``: the robot walks over materials — the friction under its four feet
    switches between 0.1 and 0.9 every few steps (recorded as ``foot_friction`` /
    ``foot_material``, :data:`egoframe.dataset.GROUND_ARRAYS`) and scales the action's effect,
    ``A·a_t·(0.4 + μ_t)``, so knowing the ground helps predict the motion.
    """
    rng = np.random.default_rng(seed)
    tex_imgs = {}
    for ti, name in enumerate(textures):
        g = np.random.default_rng([seed, ti]).random((160, 160))
        for _ in range(3):  # smooth
            g = (g + np.roll(g, 1, 0) + np.roll(g, -1, 0) + np.roll(g, 1, 1) + np.roll(g, -1, 1)) / 5
        g = (g - g.min()) / (g.max() - g.min() + 1e-9)
        tex_imgs[name] = (g * 255).astype(np.uint8)
    A = np.random.default_rng([seed, 99]).normal(0, 1, (6, 12)) / np.sqrt(12)
    scale = np.array([0.02, 0.03, 0.005, 0.04, 0.04, 0.05])
    px_per_m = 150.0
    w = DatasetWriter(Path(path), textures=list(textures), provenance={"synthetic": True, "control_dt": 0.25})
    for e in range(episodes):
        tex = textures[e % len(textures)]
        img = tex_imgs[tex]
        pos = rng.uniform(0, 160, 2)
        prev_m = np.zeros(6)

        def obs_for(m_step, pos_start, mu=None):
            frames = []
            for k in range(n_frames):
                p = pos_start + (k + 1) / n_frames * m_step[:2] * px_per_m
                r0, c0 = int(round(p[1])) % 160, int(round(p[0])) % 160
                rr = (np.arange(size) + r0) % 160
                cc = (np.arange(size) + c0) % 160
                frames.append(img[np.ix_(rr, cc)])
            dt = 0.25
            imu = np.zeros((imu_samples, 6), np.float32)
            imu[:, 0:3] = np.array([m_step[4], m_step[3], m_step[5]]) / dt
            imu[:, 3:6] = np.array([m_step[0] / dt, m_step[1] / dt, 9.81])
            imu += rng.normal(0, 0.05, imu.shape).astype(np.float32)
            info = {} if mu is None else {"foot_material": [int(mu > 0.5)] * 4, "foot_friction": [float(mu)] * 4}
            if mu is not None and not m_step.any():  # the reset observation names the materials
                info["materials"] = ["slippery", "grippy"]
            return Observation(
                frames=np.stack(frames),
                imu=imu,
                joint_positions=np.zeros(12, np.float32),
                base_pose=np.array([0, 0, 0.1, 1, 0, 0, 0.0]),
                motion=m_step,
                info=info,
            )

        mus = np.repeat(rng.choice([0.1, 0.9], size=steps // 4 + 2), 4)[: steps + 1] if ground else [None] * (steps + 1)
        observations = [obs_for(np.zeros(6), pos, mus[0])]
        actions = []
        for _t in range(steps):
            a = np.clip(rng.normal(0, 0.5, 12), -1, 1).astype(np.float32)
            gain = 1.0 if not ground else 0.4 + float(mus[_t])  # the ground under the feet as the step starts
            m = scale * (A @ a) * gain + 0.6 * prev_m + rng.normal(0, 0.1, 6) * scale
            observations.append(obs_for(m, pos, mus[_t + 1]))
            pos = pos + m[:2] * px_per_m
            actions.append(a)
            prev_m = m
        w.add_episode(observations, actions, EpisodeRecord(e, seed + e, tex, e % 3, steps, False, False))
    return Dataset(w.close())


def episode_observations(ds: Dataset, episode: int, privileged: str = "zeros") -> tuple[list[Observation], np.ndarray, np.ndarray]:
    """Observations of one dataset episode, the actions that produced them (zeros for the
    reset) and the episode's rows. ``privileged``: what ``base_pose`` and ``motion`` hold —
    ``"zeros"``, ``"nan"`` or ``"true"`` (the recorded pose and the motion of the step that
    produced each observation)."""
    rows = ds.rows_of_episodes([episode])
    obs_idx = np.flatnonzero(np.asarray(ds.obs_episode) == episode)
    motions = np.vstack([np.zeros((1, 6)), np.asarray(ds.motion[rows], np.float64)])
    if privileged not in ("zeros", "nan", "true"):
        raise ValueError(f"privileged must be 'zeros', 'nan' or 'true', got {privileged!r}")

    def fields(k: int, i: int) -> tuple[np.ndarray, np.ndarray]:
        if privileged == "true":
            return np.asarray(ds.pose[i], np.float64), motions[k] if k < len(motions) else np.zeros(6)
        fill = np.nan if privileged == "nan" else 0.0
        return np.full(7, fill), np.full(6, fill)

    observations = []
    for k, i in enumerate(obs_idx):
        pose, motion = fields(k, i)
        observations.append(Observation(frames=ds.frames[i], imu=ds.imu[i], joint_positions=ds.joints[i], base_pose=pose, motion=motion))
    produced_by = np.vstack([np.zeros((1, ds.action.shape[1]), np.float32), np.asarray(ds.action[rows])])
    return observations, produced_by, rows


def privileged_nan_copy(ds: Dataset, path: Path, *, ground: bool = True) -> Dataset:
    """A copy of ``ds`` at ``path`` whose privileged arrays (``pose``, ``motion``,
    ``prev_motion``) are NaN — and, with ``ground`` on data that records the ground under the
    feet, ``foot_friction`` NaN and ``foot_material`` −1 ("unknown"); every other file is a
    symbolic link to the original."""
    import os

    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    nan_arrays = ["pose", "motion", "prev_motion"]
    if ground and ds.has_ground:
        nan_arrays += ["foot_friction", "foot_material"]
    for f in Path(ds.path).iterdir():
        if f.suffix == ".npy" and f.stem in nan_arrays:
            continue
        os.symlink(f.resolve(), path / f.name)
    for name in nan_arrays:
        arr = np.asarray(getattr(ds, name))
        fill = -1 if np.issubdtype(arr.dtype, np.integer) else np.nan
        np.save(path / f"{name}.npy", np.full(arr.shape, fill, arr.dtype))
    return Dataset(path)


def _read_only(a) -> np.ndarray:
    """A read-only copy of ``a`` (same dtype): what the suite hands ``predict`` and ``observe``."""
    out = np.array(a, copy=True)
    out.setflags(write=False)
    return out


def _explain_in_place(model, call: str, exc: ValueError) -> AssertionError | None:
    """The AssertionError for a ``ValueError`` raised by writing to a read-only input (None for any other)."""
    if "read-only" not in str(exc):
        return None
    why = ("the planner scores its candidate actions through it and then executes the one it scored best, from the same "
           "array" if call.startswith("predict") else "the control loop keeps the observation and the executed action")
    return AssertionError(
        f"{_name(model)}.{call} modified its input array in place ({exc}; the suite passes read-only arrays): "
        f"{call.split('(')[0]}() must not modify its input — {why}; copy an array before editing it"
    )


def _predict(model, candidates, *, span: bool = False) -> np.ndarray:
    """``model.predict`` (or ``predict_span``) on a read-only copy of ``candidates``; an in-place
    write to them becomes an AssertionError saying predict must not modify its input."""
    method = "predict_span" if span else "predict"
    try:
        return np.asarray(getattr(model, method)(_read_only(candidates)))
    except ValueError as exc:
        err = _explain_in_place(model, f"{method}(candidates)", exc)
        if err is None:
            raise
        raise err from exc


def _observe(model, obs, action) -> None:
    """``model.observe`` with a read-only action (the observation's arrays are the dataset's,
    read-only); an in-place write becomes an AssertionError."""
    try:
        model.observe(obs, _read_only(action))
    except ValueError as exc:
        err = _explain_in_place(model, "observe(observation, action)", exc)
        if err is None:
            raise
        raise err from exc


def _online(model, observations, produced_by, actions, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Online predictions (next step and span) along an episode; a read of a privileged field
    (``SensedObservation`` raises) becomes an AssertionError naming it."""
    from ..control import PrivilegedAccessError

    model.start_episode()
    out, out_span = [], []
    for k, a in enumerate(actions):
        try:
            _observe(model, observations[k], produced_by[k])
            out.append(_predict(model, np.asarray(a)[None])[0])
            out_span.append(_predict(model, np.asarray(a)[None], span=True)[0])
        except PrivilegedAccessError as exc:
            raise AssertionError(
                f"the self-model read a privileged field online ({what}, step {k}): {exc}. A self-model may read only "
                "Observation.frames, .imu and .joint_positions (base_pose and motion are labels for training and scoring)"
            ) from exc
    return np.array(out), np.array(out_span)


# ----------------------------------------------------------------------- contract
def check_self_model(factory: Callable[[], object], dataset_factory: Callable[[], Dataset], *, seed: int = 0) -> dict:
    """Run the SelfModel contract (the module docstring lists the checks; each ``check_*``
    function below documents its own). ``factory()`` makes a fresh, unfitted model — a
    residual model with its base already given (``set_base``) — and is called again by the
    checks that need a second model (training augmentation). Returns a few measured figures."""
    ds = dataset_factory()
    split = split_by_episode(ds, val_fraction=0.2, test_fraction=0.2, seed=seed)
    model = factory()
    check_declarations(model)
    base_before = _base_predictions(model, ds, split.test)
    report = check_fit(model, ds, split, seed=seed)
    pred = check_predictions(model, ds, split.test)
    ep = int(np.asarray(ds.episode)[split.test[0]])
    check_span(model, ds, ds.rows_of_episodes([ep]))
    if model.supports("offline_only"):
        check_offline_only(model, ds, ep)
    else:
        check_online(model, ds, ep, seed=seed)
        if model.supports("memory"):
            check_memory(model, ds, ep)
        if model.supports("plan_precision"):
            check_plan_precision(model, ds, ep, seed=seed)
    check_privileged_arrays(model, ds, split.test, pred)
    check_checkpoints(model, ds, split.test, ds.rows_of_episodes([ep]))
    if model.supports("set_base"):
        check_set_base(model, ds, split.test, base_before)
    if model.supports("fine_tune"):
        check_fine_tune(model, ds, split.test, seed=seed)
    if model.supports("training_augmentation"):
        check_training_augmentation(factory, model, ds, split, ep, seed=seed)
    start_loss = report.curve[0][3] if report.curve else float("inf")
    return {"best_val_loss": report.best_val_loss, "start_val_loss": start_loss, "samples_per_s": report.samples_per_s,
            "abilities": model.abilities()}


def _name(model) -> str:
    return f"{type(model).__name__}" + (f" ('{model.name}')" if getattr(model, "name", "") else "")


def _base_predictions(model, ds: Dataset, rows: np.ndarray) -> np.ndarray | None:
    if not model.supports("set_base"):
        return None
    base = model.base
    assert base is not None, (
        f"{_name(model)} declares set_base (a residual model) but has no base: the factory given to check_self_model must "
        "call set_base(trained base model)"
    )
    return np.asarray(base.predict_rows(ds, rows))


def check_declarations(model) -> None:
    """The optional abilities are declared consistently (before fitting):
    :meth:`~egoframe.interfaces.SelfModel.supports` answers True or False for every name of
    :data:`~egoframe.interfaces.selfmodel.ABILITIES` and refuses an unknown name (ValueError); a
    declared method ability (``set_base``, ``fine_tune``, ``training_augmentation``) is
    implemented by the model's class, not left to the interface's placeholder; ``span`` is an
    integer >= 1; a declared ``memory`` lists positive steps; a model that reads the privileged
    ground (``uses_ground``) declares ``offline_only``."""
    from ..interfaces.selfmodel import ABILITIES, ABILITY_METHODS, implements

    for ability in ABILITIES:
        answer = model.supports(ability)
        assert isinstance(answer, (bool, np.bool_)), f"{_name(model)}.supports({ability!r}) returned {answer!r}, not True or False"
    try:
        model.supports("no_such_ability")
    except ValueError:
        pass
    else:
        raise AssertionError(f"{_name(model)}.supports() accepted an unknown ability name (it must raise ValueError)")
    for ability, method in ABILITY_METHODS.items():
        if model.supports(ability) and not implements(model, method):
            raise AssertionError(f"{_name(model)} declares the ability {ability!r} but does not implement {method}()")
    span = model.span
    assert isinstance(span, (int, np.integer)) and span >= 1, f"span must be an integer >= 1, got {span!r}"
    if model.supports("memory"):
        memory = tuple(model.memory)
        assert all(isinstance(k, (int, np.integer)) and k >= 1 for k in memory), f"memory must list steps >= 1, got {memory!r}"
    if model.uses_ground:
        assert model.supports("offline_only"), (
            f"{_name(model)} reads the privileged ground under the feet (uses_ground) but does not declare offline_only: a live "
            "robot cannot sense it"
        )


def check_fit(model, ds: Dataset, split, *, seed: int):
    """Fitting on tiny data gives a finite best validation loss lower than the candidate-0
    (start) loss of the learning curve."""
    report = model.fit(ds, split.train, split.val, seed=seed)
    start_loss = report.curve[0][3] if report.curve else float("inf")
    assert np.isfinite(report.best_val_loss), "best validation loss is not finite"
    assert report.best_val_loss < start_loss, f"fitting did not lower the validation loss ({start_loss} → {report.best_val_loss})"
    return report


def check_predictions(model, ds: Dataset, rows: np.ndarray) -> np.ndarray:
    """``predict_rows`` gives (n, 6) finite predictions in physical units: their spread is not
    far larger than the targets' and their means are not far from the targets'."""
    pred = np.asarray(model.predict_rows(ds, rows))
    assert pred.shape == (len(rows), 6), f"predict_rows shape {pred.shape}"
    assert np.all(np.isfinite(pred)), "predict_rows gave non-finite values"
    y = np.asarray(ds.motion[rows], np.float64)
    ystd = y.std(axis=0) + 1e-9
    assert np.all(pred.std(axis=0) < 5 * ystd), "predictions are not in physical units (spread far larger than the targets')"
    assert np.all(np.abs(pred.mean(axis=0) - y.mean(axis=0)) < 3 * ystd), "prediction means are far from the targets' (units?)"
    return pred


def check_span(model, ds: Dataset, rows: np.ndarray) -> None:
    """The ``span`` ability, offline. Every model: ``predict_span_rows`` gives (n, 6) finite
    values. Not declared (``span == 1``): they equal ``predict_rows``. Declared (``span > 1``):
    they are not simply the next-step predictions (the motion over ``span`` steps is not the
    motion of one). The online ``predict_span`` (shape, batch == singles, online == offline)
    is checked by :func:`check_online`."""
    step = np.asarray(model.predict_rows(ds, rows))
    span_pred = np.asarray(model.predict_span_rows(ds, rows))
    assert span_pred.shape == (len(rows), 6), (
        f"predict_span_rows shape {span_pred.shape}, expected ({len(rows)}, 6): the motion over the span, one row per row"
        + (f" (the model declares span {model.span})" if model.supports("span") else "")
    )
    assert np.all(np.isfinite(span_pred)), "predict_span_rows gave non-finite values"
    if not model.supports("span"):
        np.testing.assert_allclose(span_pred, step, atol=1e-6, err_msg="a span-1 model's span prediction differs from its next-step prediction")
    else:
        assert not np.allclose(span_pred, step, atol=1e-9, rtol=1e-6), (
            f"{_name(model)} declares span {model.span} but its span predictions equal its next-step predictions: predict_span "
            f"must give the motion over the next {model.span} steps"
        )


def check_online(model, ds: Dataset, ep: int, *, seed: int) -> None:
    """The online path along episode ``ep`` (a model that is not ``offline_only``).

    Privileged fields: the episode is run three times — (1) with observations whose
    ``base_pose`` and ``motion`` raise when read (:class:`~egoframe.control.SensedObservation`,
    what the control loop hands a model), (2) with those fields NaN, (3) with the true values;
    a model that reads them fails (1) with a message naming the field, or gives non-finite or
    different predictions in (2) than in (3). Predictions that are not finite in (1) or (3)
    fail first, as such (the model's online path is broken, whatever it reads). Then: online ``predict`` / ``predict_span`` equal
    ``predict_rows`` / ``predict_span_rows`` along the episode (1e-5); a batch of N candidates
    equals N single calls (1e-5) and has shape (N, 6), for both."""
    from ..control import SensedObservation

    observations, produced_by, ep_rows = episode_observations(ds, ep)
    offline = np.asarray(model.predict_rows(ds, ep_rows))
    offline_span = np.asarray(model.predict_span_rows(ds, ep_rows))
    ep_actions = [np.asarray(ds.action[r]) for r in ep_rows]
    true_obs, _, _ = episode_observations(ds, ep, privileged="true")
    nan_obs, _, _ = episode_observations(ds, ep, privileged="nan")
    sensed = _online(model, [SensedObservation(o) for o in true_obs], produced_by, ep_actions, "its base_pose and motion raise when read")
    nan_pred, nan_span = _online(model, nan_obs, produced_by, ep_actions, "base_pose and motion are NaN")
    true_pred, true_span = _online(model, true_obs, produced_by, ep_actions, "the true base_pose and motion")
    # finite first: a model whose online predictions are never finite does not read the privileged fields, it is broken
    for (step, span), fields in ((sensed, "never read (they raise when read)"), ((true_pred, true_span), "true")):
        for values, method in ((step, "predict"), (span, "predict_span")):
            bad = np.flatnonzero(~np.all(np.isfinite(values.reshape(len(values), -1)), axis=1))
            if len(bad):
                raise AssertionError(
                    f"online {method}() gave non-finite values at {len(bad)} of {len(values)} steps of episode {ep} (first at step "
                    f"{int(bad[0])}: {values[bad[0]].tolist()}) with the observations' privileged fields {fields}: online "
                    "predictions must be finite (offline predict_rows was; observe/predict is the path the controller uses)"
                )
    assert np.all(np.isfinite(nan_pred)) and np.all(np.isfinite(nan_span)), (
        "online predictions are not finite when the observations' privileged fields (base_pose, motion) are NaN: the model "
        "reads them (a self-model may use only frames, IMU and joint positions)"
    )
    if not (np.array_equal(nan_pred, true_pred) and np.array_equal(nan_span, true_span)):
        worst = float(np.max(np.abs(nan_pred - true_pred)))
        raise AssertionError(
            "online predictions change with the observations' privileged fields (NaN vs the true base_pose and motion; "
            f"largest difference {worst:.3g}): the model reads them (a self-model may use only frames, IMU and joint positions)"
        )
    np.testing.assert_allclose(true_pred, offline, atol=1e-5, rtol=1e-4,
                               err_msg="online predictions (with the true privileged fields) differ from predict_rows")

    model.start_episode()
    online, online_span = [], []
    rng = np.random.default_rng(seed)
    for k, r in enumerate(ep_rows):
        _observe(model, observations[k], produced_by[k])
        online.append(_predict(model, np.asarray(ds.action[r])[None])[0])
        online_span.append(_predict(model, np.asarray(ds.action[r])[None], span=True)[0])
        if k == 1:
            cands = np.clip(rng.normal(0, 0.5, (7, ds.action.shape[1])), -1, 1).astype(np.float32)
            batch = _predict(model, cands)
            assert batch.shape == (7, 6), f"predict shape {batch.shape}"
            singles = np.vstack([_predict(model, c[None]) for c in cands])
            np.testing.assert_allclose(batch, singles, atol=1e-5, rtol=1e-5, err_msg="a batch of N candidates differs from N single calls")
            batch_span = _predict(model, cands, span=True)
            assert batch_span.shape == (7, 6), f"predict_span shape {batch_span.shape}, expected (7, 6) for 7 candidates"
            assert np.all(np.isfinite(batch_span)), "predict_span gave non-finite values"
            singles_span = np.vstack([_predict(model, c[None], span=True) for c in cands])
            np.testing.assert_allclose(batch_span, singles_span, atol=1e-5, rtol=1e-5, err_msg="predict_span: a batch differs from single calls")
    np.testing.assert_allclose(np.array(online), offline, atol=1e-5, rtol=1e-4, err_msg="online predictions differ from predict_rows")
    np.testing.assert_allclose(np.array(online_span), offline_span, atol=1e-5, rtol=1e-4, err_msg="online span predictions differ from predict_span_rows")


def check_plan_precision(model, ds: Dataset, ep: int, *, seed: int) -> None:
    """The ``plan_precision`` ability (declared). Along episode ``ep``, batches of 64 candidates:
    under ``"bf16"`` the predictions (step and span) are finite, of shape (64, 6), and differ from
    the float32 ones by at most 5 % of the candidates' spread in the median and 50 % at worst
    (bfloat16 keeps 8 bits of mantissa: ~0.4 % of each product, and a context that dominates the
    activations leaves the candidates' differences a small part of them: measured 1-3 % median,
    up to 11 % for imu_ekf) and come back as float32/float64 arrays; back under ``"fp32"`` they
    equal the float32 ones again; one-row and offline (``predict_rows``) predictions are unchanged
    by the setting; an unknown precision is a ValueError."""
    observations, produced_by, ep_rows = episode_observations(ds, ep)
    rng = np.random.default_rng(seed)
    cands = np.clip(rng.normal(0, 0.5, (64, ds.action.shape[1])), -1, 1).astype(np.float32)
    model.set_plan_precision("fp32")
    offline = np.asarray(model.predict_rows(ds, ep_rows))
    model.set_plan_precision("bf16")
    np.testing.assert_array_equal(np.asarray(model.predict_rows(ds, ep_rows)), offline,
                                  err_msg="predict_rows changed under plan precision bf16 (offline predictions must be unaffected)")
    try:
        model.set_plan_precision("fp8")
    except ValueError:
        pass
    else:
        raise AssertionError("set_plan_precision('fp8') must raise ValueError (the choices are 'fp32', 'bf16')")
    try:
        for k in range(min(3, len(ep_rows))):
            model.set_plan_precision("fp32")
            model.start_episode()
            for j in range(k + 1):
                _observe(model, observations[j], produced_by[j])
            ref, ref_span = _predict(model, cands), _predict(model, cands, span=True)
            one = _predict(model, cands[:1])
            model.set_plan_precision("bf16")
            low, low_span = _predict(model, cands), _predict(model, cands, span=True)
            assert low.shape == (64, 6) and low_span.shape == (64, 6), f"bf16 predictions have shapes {low.shape}, {low_span.shape}"
            assert np.all(np.isfinite(low)) and np.all(np.isfinite(low_span)), "bf16 candidate predictions are not finite"
            assert low.dtype in (np.float32, np.float64) and low_span.dtype in (np.float32, np.float64), (
                f"bf16 candidate predictions come back as {low.dtype} / {low_span.dtype}: return float32 or float64 arrays")
            for a, b, what in ((low, ref, "predict"), (low_span, ref_span, "predict_span")):
                scale = np.maximum(b.std(axis=0), 1e-3 * (np.abs(b).mean(axis=0) + 1e-9))
                err = np.abs(a - b) / scale
                typical, worst = float(np.median(err)), float(err.max())
                assert typical <= 0.05 and worst <= 0.5, (
                    f"{what} of 64 candidates under plan precision bf16 differs from float32 by {typical:.3g} (median) and "
                    f"{worst:.3g} (largest) of the candidates' spread (at most 0.05 and 0.5): the low-precision path computes "
                    "something else")
            np.testing.assert_array_equal(_predict(model, cands[:1]), one,
                                          err_msg="a one-row prediction changed under plan precision bf16 (it must stay float32)")
            model.set_plan_precision("fp32")
            np.testing.assert_array_equal(_predict(model, cands), ref, err_msg="back under fp32 the predictions differ")
    finally:
        model.set_plan_precision("fp32")


def _online_with_first_frames(model, ds: Dataset, ep: int, invert_first: bool) -> np.ndarray:
    observations, produced_by, ep_rows = episode_observations(ds, ep)
    if invert_first:
        o = observations[0]
        observations[0] = Observation(frames=255 - np.asarray(o.frames), imu=o.imu, joint_positions=o.joint_positions,
                                      base_pose=o.base_pose, motion=o.motion)
    model.start_episode()
    out = []
    for k, r in enumerate(ep_rows):
        _observe(model, observations[k], produced_by[k])
        out.append(_predict(model, np.asarray(ds.action[r])[None])[0])
    return np.array(out)


def check_memory(model, ds: Dataset, ep: int) -> None:
    """The ``memory`` ability (declared: ``memory`` lists past steps ``k``). Online along
    episode ``ep``, the frames of the first (reset) observation are inverted: the prediction
    of step 1 — whose context frames are unchanged but whose memory reaches back to that
    observation — must change (the memory frames are used), and the prediction of step
    ``max(memory) + 1`` — where no declared memory step reaches it — must not (the model
    remembers what it declares, no more). Online == offline with memory is checked by
    :func:`check_online`."""
    memory = tuple(int(k) for k in model.memory)
    plain = _online_with_first_frames(model, ds, ep, False)
    changed = _online_with_first_frames(model, ds, ep, True)
    assert len(plain) > 1, "check_memory needs an episode of at least 2 steps"
    assert not np.array_equal(plain[1], changed[1]), (
        f"{_name(model)} declares memory {memory} but its prediction at step 1 does not change when the frames of the "
        "observation 1 step back (the reset's) change: the memory frames are ignored"
    )
    beyond = max(memory) + 1
    if beyond < len(plain):
        np.testing.assert_array_equal(
            plain[beyond], changed[beyond],
            err_msg=f"{_name(model)} declares memory {memory}, yet its prediction at step {beyond} changes with the frames of the "
                    f"observation {beyond} steps back: it remembers more than it declares",
        )


def check_offline_only(model, ds: Dataset, ep: int) -> None:
    """The ``offline_only`` ability (declared): the model cannot run in a live episode, so
    ``observe`` must refuse the episode's first observation with an exception whose message
    says so (contains "offline"); its offline predictions are checked as any model's."""
    observations, produced_by, _ = episode_observations(ds, ep)
    model.start_episode()
    try:
        model.observe(observations[0], produced_by[0])
    except Exception as exc:  # noqa: BLE001 - any refusal, as long as it says why
        assert "offline" in str(exc).lower(), (
            f"{_name(model)} declares offline_only and observe() raised, but with a message that does not say the model is "
            f"offline-only: {type(exc).__name__}: {exc}"
        )
    else:
        raise AssertionError(f"{_name(model)} declares offline_only but observe() accepted an observation of a live episode; "
                             "it must refuse with a message saying it is offline-only")
    finally:
        model.start_episode()


def check_privileged_arrays(model, ds: Dataset, rows: np.ndarray, pred: np.ndarray) -> None:
    """Offline, ``predict_rows`` on a copy of the dataset whose privileged arrays (``pose``,
    ``motion``, ``prev_motion``; and the ground under the feet — ``foot_friction``,
    ``foot_material`` — unless the model declares ``uses_ground``) are NaN gives the same
    finite predictions as on the dataset itself."""
    ground = not model.uses_ground
    names = "pose, motion, prev_motion" + (", foot_friction, foot_material" if ground and ds.has_ground else "")
    with tempfile.TemporaryDirectory() as d:
        blind = privileged_nan_copy(ds, Path(d) / "privileged_nan", ground=ground)
        blind_pred = np.asarray(model.predict_rows(blind, rows))
        assert np.all(np.isfinite(blind_pred)), (
            f"predict_rows gives non-finite values on a dataset whose privileged arrays ({names}) are NaN: "
            "the model reads them at prediction time" + (" (a model that reads the ground must declare uses_ground)" if "foot" in names else "")
        )
        assert np.array_equal(blind_pred, pred), (
            f"predict_rows changes when the dataset's privileged arrays ({names}) are NaN "
            f"(largest difference {float(np.max(np.abs(blind_pred - pred))):.3g}): the model reads labels at prediction time"
        )


def check_checkpoints(model, ds: Dataset, rows: np.ndarray, span_rows: np.ndarray) -> None:
    """``save`` → ``load`` gives the same predictions (next step and span, 1e-6); a corrupt or
    truncated checkpoint raises :class:`~egoframe.errors.ArtifactError`; a checkpoint carrying
    pickled code raises ArtifactError without running it."""
    pred = np.asarray(model.predict_rows(ds, rows))
    span_pred = np.asarray(model.predict_span_rows(ds, span_rows))
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        ck = d / "model.pt"
        model.save(ck)
        loaded = type(model).load(ck)
        np.testing.assert_allclose(np.asarray(loaded.predict_rows(ds, rows)), pred, atol=1e-6, rtol=1e-6, err_msg="save → load changed predictions")
        np.testing.assert_allclose(np.asarray(loaded.predict_span_rows(ds, span_rows)), span_pred, atol=1e-6, rtol=1e-6,
                                   err_msg="save → load changed span predictions")
        # corrupt files
        for name, data in (("garbage.pt", b"not a checkpoint at all" * 10), ("truncated.pt", ck.read_bytes()[: max(1, ck.stat().st_size // 3)])):
            (d / name).write_bytes(data)
            try:
                type(model).load(d / name)
            except ArtifactError:
                pass
            else:
                raise AssertionError(f"loading a corrupt checkpoint ({name}) did not raise ArtifactError")
        # arbitrary pickled code must never run
        _CANARY["called"] = False
        evil = d / "evil.pt"
        try:
            import torch

            torch.save({"payload": _Evil()}, evil)
        except ImportError:
            evil.write_bytes(pickle.dumps({"payload": _Evil()}))
        try:
            type(model).load(evil)
        except ArtifactError:
            pass
        else:
            raise AssertionError("a checkpoint carrying pickled code loaded without ArtifactError")
        assert not _CANARY["called"], "loading a checkpoint executed pickled code"


def check_set_base(model, ds: Dataset, rows: np.ndarray, base_before: np.ndarray) -> None:
    """The ``set_base`` ability (declared: a residual model, given its base by the factory).
    The base stays frozen: fitting the residual leaves the base's predictions unchanged. The
    checkpoint carries the base: a model loaded from it, with no base given, has a base that
    predicts as the original one and still declares ``set_base``."""
    after = np.asarray(model.base.predict_rows(ds, rows))
    assert np.array_equal(after, base_before), (
        f"fitting {_name(model)} changed its base model's predictions (largest difference "
        f"{float(np.max(np.abs(after - base_before))):.3g}): a residual's base must stay frozen"
    )
    with tempfile.TemporaryDirectory() as d:
        ck = Path(d) / "residual.pt"
        model.save(ck)
        try:
            loaded = type(model).load(ck)
        except Exception as exc:  # noqa: BLE001
            raise AssertionError(f"a residual model's checkpoint does not load on its own ({type(exc).__name__}: {exc}): it must carry its base") from exc
        assert loaded.supports("set_base"), "a residual model loaded from its checkpoint no longer declares set_base"
        assert loaded.base is not None, "a residual model loaded from its checkpoint has no base: the checkpoint must carry it"
        np.testing.assert_allclose(np.asarray(loaded.base.predict_rows(ds, rows)), base_before, atol=1e-6, rtol=1e-6,
                                   err_msg="the base inside a residual model's checkpoint predicts differently from the base it was given")


def check_fine_tune(model, ds: Dataset, rows: np.ndarray, *, seed: int) -> dict:
    """The ``fine_tune`` ability (declared). A copy of the fitted model (through its
    checkpoint) is fine-tuned on a few rows it was not fitted on (``mode="full"``, 5 epochs,
    validating on the same rows): it returns a dict with a ``method``; its predictions on those
    rows are finite, have changed, and are not much worse on them (mean squared error, in units
    of the targets' variance, at most 1.5× the error before); ``save`` → ``load`` keeps the
    fine-tuned predictions."""
    with tempfile.TemporaryDirectory() as d:
        ck = Path(d) / "before.pt"
        model.save(ck)
        tuned = type(model).load(ck)
        before = np.asarray(tuned.predict_rows(ds, rows))
        info = tuned.fine_tune(ds, rows, rows, mode="full", max_epochs=5, seed=seed)
        assert isinstance(info, dict) and "method" in info, f"fine_tune must return a dict with at least 'method', got {info!r}"
        after = np.asarray(tuned.predict_rows(ds, rows))
        assert after.shape == (len(rows), 6), f"predict_rows shape {after.shape} after fine-tuning"
        assert np.all(np.isfinite(after)), "predictions after fine-tuning are not finite"
        assert not np.array_equal(after, before), (
            f"{_name(model)} declares fine_tune but fine-tuning on {len(rows)} rows for 5 epochs left every prediction unchanged"
        )
        y = np.asarray(ds.motion[rows], np.float64)
        var = y.var(axis=0) + 1e-12
        err_before = float(np.mean((before - y) ** 2 / var))
        err_after = float(np.mean((after - y) ** 2 / var))
        assert err_after <= 1.5 * err_before + 1e-9, (
            f"fine-tuning made the predictions on its own training rows much worse (normalised MSE {err_before:.3g} → {err_after:.3g})"
        )
        tuned.save(Path(d) / "after.pt")
        again = type(model).load(Path(d) / "after.pt")
        np.testing.assert_allclose(np.asarray(again.predict_rows(ds, rows)), after, atol=1e-6, rtol=1e-6,
                                   err_msg="save → load after fine-tuning lost the fine-tuned state")
    return info


class _InvertFrames:
    """A training-time frame randomizer that inverts every frame and counts its calls."""

    name, moment, probability, training_augmentation = "kit_invert", "frame", 1.0, True

    def __init__(self):
        self.calls = 0
        self.bad: list[str] = []

    def sample(self, rng):
        return {"u": float(rng.random())}

    def apply_frame(self, frame, values, index=None):
        self.calls += 1
        if np.ndim(frame) != 2 or np.asarray(frame).dtype != np.uint8:
            self.bad.append(f"shape {np.shape(frame)}, dtype {np.asarray(frame).dtype}")
        return 255 - np.asarray(frame)


def check_training_augmentation(factory, fitted, ds: Dataset, split, ep: int, *, seed: int) -> None:
    """The ``training_augmentation`` ability (declared). A second model from the factory,
    given a frame randomizer that inverts every frame, is fitted with the same seed: the
    randomizer is applied to training frames (single 2-D uint8 frames), the fitted model
    differs from the one fitted without it, and the randomizer is never applied at
    prediction (``predict_rows``, and online unless the model is offline-only)."""
    aug = _InvertFrames()
    m = factory()
    m.set_training_augmentation([aug])
    m.fit(ds, split.train, split.val, seed=seed)
    assert aug.calls > 0, f"{_name(m)} declares training_augmentation but never applied the randomizer to a training frame"
    assert not aug.bad, f"the training augmentation was given something other than one 2-D uint8 frame: {aug.bad[0]}"
    aug.calls = 0
    rows = split.test
    pred = np.asarray(m.predict_rows(ds, rows))
    if not m.supports("offline_only"):
        observations, produced_by, ep_rows = episode_observations(ds, ep)
        m.start_episode()
        for k in range(min(3, len(ep_rows))):
            _observe(m, observations[k], produced_by[k])
            _predict(m, np.asarray(ds.action[ep_rows[k]])[None])
    assert aug.calls == 0, f"{_name(m)} applied its training augmentation at prediction time ({aug.calls} frames)"
    assert not np.array_equal(pred, np.asarray(fitted.predict_rows(ds, rows))), (
        f"{_name(m)} declares training_augmentation, but training with every frame inverted gave the same model as without: "
        "the augmented frames are not what it trains on"
    )
