"""Contract suite for :class:`egoframe.interfaces.SelfModel` plugins, and a synthetic dataset.

Use from pytest::

    from egoframe.testing.selfmodel import check_self_model, make_synthetic_dataset

    def test_my_model(tmp_path):
        ds = make_synthetic_dataset(tmp_path / "data")
        check_self_model(lambda: MyModel(MyConfig(...)), lambda: ds)

``check_self_model`` asserts that fitting on tiny data lowers the validation loss; that
predictions have shape (N, 6), are finite and in physical units; that save → load gives
identical predictions; that a batch of N candidates equals N single calls (1e-5); that
offline ``predict_rows`` agrees with the online ``observe``/``predict`` path along an episode;
that a corrupt checkpoint raises :class:`~egoframe.errors.ArtifactError`; and that loading a
checkpoint never unpickles arbitrary code.

**Privileged data** (a model reads only what the robot senses — frames, IMU, joint positions —
and the actions; never the true pose or motion): the online path is run three times along
the same episode — (1) with observations whose ``base_pose`` and ``motion`` *raise* when read
(:class:`~egoframe.control.SensedObservation`, what the control loop hands a model), (2) with
those fields set to NaN, (3) with the true values (the "normal path"). A model that reads them
fails (1) with a message naming the field, or gives different (or NaN) predictions in (2) than
in (3); (3) must also agree with ``predict_rows``. Offline, ``predict_rows`` on a copy of the
dataset whose privileged arrays (``pose``, ``motion``, ``prev_motion``) are NaN must give the
same finite predictions as on the dataset itself.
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
) -> Dataset:
    """A small dataset of fake observations whose frames shift with the body's motion.

    Motion of step t: ``m_t = A·a_t + 0.6·m_{t−1} + noise`` (a stand-in for body dynamics),
    so the context step's motion — visible as the shift between its frames and in its IMU
    samples — helps predict the next. Frames are crops of a smooth random texture moving
    with the accumulated displacement; the IMU reads rates and velocities plus gravity.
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

        def obs_for(m_step, pos_start):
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
            return Observation(
                frames=np.stack(frames),
                imu=imu,
                joint_positions=np.zeros(12, np.float32),
                base_pose=np.array([0, 0, 0.1, 1, 0, 0, 0.0]),
                motion=m_step,
            )

        observations = [obs_for(np.zeros(6), pos)]
        actions = []
        for _t in range(steps):
            a = np.clip(rng.normal(0, 0.5, 12), -1, 1).astype(np.float32)
            m = scale * (A @ a) + 0.6 * prev_m + rng.normal(0, 0.1, 6) * scale
            observations.append(obs_for(m, pos))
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


def privileged_nan_copy(ds: Dataset, path: Path) -> Dataset:
    """A copy of ``ds`` at ``path`` whose privileged arrays (``pose``, ``motion``,
    ``prev_motion``) are NaN; every other file is a symbolic link to the original."""
    import os

    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    nan_arrays = ("pose", "motion", "prev_motion")
    for f in Path(ds.path).iterdir():
        if f.suffix == ".npy" and f.stem in nan_arrays:
            continue
        os.symlink(f.resolve(), path / f.name)
    for name in nan_arrays:
        arr = np.asarray(getattr(ds, name))
        np.save(path / f"{name}.npy", np.full(arr.shape, np.nan, arr.dtype))
    return Dataset(path)


def _online(model, observations, produced_by, actions, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Online predictions (next step and span) along an episode; a read of a privileged field
    (``SensedObservation`` raises) becomes an AssertionError naming it."""
    from ..control import PrivilegedAccessError

    model.start_episode()
    out, out_span = [], []
    for k, a in enumerate(actions):
        try:
            model.observe(observations[k], produced_by[k])
            out.append(np.asarray(model.predict(np.asarray(a)[None]))[0])
            out_span.append(np.asarray(model.predict_span(np.asarray(a)[None]))[0])
        except PrivilegedAccessError as exc:
            raise AssertionError(
                f"the self-model read a privileged field online ({what}, step {k}): {exc}. A self-model may read only "
                "Observation.frames, .imu and .joint_positions (base_pose and motion are labels for training and scoring)"
            ) from exc
    return np.array(out), np.array(out_span)


# ----------------------------------------------------------------------- contract
def check_self_model(factory: Callable[[], object], dataset_factory: Callable[[], Dataset], *, seed: int = 0) -> dict:
    """Run the SelfModel contract; returns a few measured figures for information."""
    ds = dataset_factory()
    split = split_by_episode(ds, val_fraction=0.2, test_fraction=0.2, seed=seed)
    model = factory()
    report = model.fit(ds, split.train, split.val, seed=seed)
    start_loss = report.curve[0][3] if report.curve else float("inf")
    assert np.isfinite(report.best_val_loss), "best validation loss is not finite"
    assert report.best_val_loss < start_loss, f"fitting did not lower the validation loss ({start_loss} → {report.best_val_loss})"

    # shapes and units
    rows = split.test
    pred = np.asarray(model.predict_rows(ds, rows))
    assert pred.shape == (len(rows), 6), f"predict_rows shape {pred.shape}"
    assert np.all(np.isfinite(pred)), "predict_rows gave non-finite values"
    y = np.asarray(ds.motion[rows], np.float64)
    ystd = y.std(axis=0) + 1e-9
    assert np.all(pred.std(axis=0) < 5 * ystd), "predictions are not in physical units (spread far larger than the targets')"
    assert np.all(np.abs(pred.mean(axis=0) - y.mean(axis=0)) < 3 * ystd), "prediction means are far from the targets' (units?)"

    # online path == offline along an episode; batch == singles
    ep = int(np.asarray(ds.episode)[rows[0]])
    observations, produced_by, ep_rows = episode_observations(ds, ep)
    offline = np.asarray(model.predict_rows(ds, ep_rows))
    span = int(getattr(model, "span", 1))
    assert span >= 1, f"span must be >= 1, got {span}"
    offline_span = np.asarray(model.predict_span_rows(ds, ep_rows))
    assert offline_span.shape == (len(ep_rows), 6), f"predict_span_rows shape {offline_span.shape}"
    assert np.all(np.isfinite(offline_span)), "predict_span_rows gave non-finite values"
    if span == 1:
        np.testing.assert_allclose(offline_span, offline, atol=1e-6, err_msg="a span-1 model's span prediction differs from its next-step prediction")
    # privileged fields online: raise on access, then NaN, then the true values (module docstring)
    from ..control import SensedObservation

    ep_actions = [np.asarray(ds.action[r]) for r in ep_rows]
    true_obs, _, _ = episode_observations(ds, ep, privileged="true")
    nan_obs, _, _ = episode_observations(ds, ep, privileged="nan")
    _online(model, [SensedObservation(o) for o in true_obs], produced_by, ep_actions, "its base_pose and motion raise when read")
    nan_pred, nan_span = _online(model, nan_obs, produced_by, ep_actions, "base_pose and motion are NaN")
    true_pred, true_span = _online(model, true_obs, produced_by, ep_actions, "the true base_pose and motion")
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
        model.observe(observations[k], produced_by[k])
        online.append(np.asarray(model.predict(np.asarray(ds.action[r])[None]))[0])
        online_span.append(np.asarray(model.predict_span(np.asarray(ds.action[r])[None]))[0])
        if k == 1:
            cands = np.clip(rng.normal(0, 0.5, (7, ds.action.shape[1])), -1, 1).astype(np.float32)
            batch = np.asarray(model.predict(cands))
            assert batch.shape == (7, 6), f"predict shape {batch.shape}"
            singles = np.vstack([np.asarray(model.predict(c[None])) for c in cands])
            np.testing.assert_allclose(batch, singles, atol=1e-5, rtol=1e-5, err_msg="a batch of N candidates differs from N single calls")
            batch_span = np.asarray(model.predict_span(cands))
            assert batch_span.shape == (7, 6), f"predict_span shape {batch_span.shape}"
            singles_span = np.vstack([np.asarray(model.predict_span(c[None])) for c in cands])
            np.testing.assert_allclose(batch_span, singles_span, atol=1e-5, rtol=1e-5, err_msg="predict_span: a batch differs from single calls")
    np.testing.assert_allclose(np.array(online), offline, atol=1e-5, rtol=1e-4, err_msg="online predictions differ from predict_rows")
    np.testing.assert_allclose(np.array(online_span), offline_span, atol=1e-5, rtol=1e-4, err_msg="online span predictions differ from predict_span_rows")

    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        # offline: the privileged arrays must not matter to predict_rows
        blind = privileged_nan_copy(ds, d / "privileged_nan")
        blind_pred = np.asarray(model.predict_rows(blind, rows))
        assert np.all(np.isfinite(blind_pred)), (
            "predict_rows gives non-finite values on a dataset whose privileged arrays (pose, motion, prev_motion) are NaN: "
            "the model reads them at prediction time"
        )
        assert np.array_equal(blind_pred, pred), (
            "predict_rows changes when the dataset's privileged arrays (pose, motion, prev_motion) are NaN "
            f"(largest difference {float(np.max(np.abs(blind_pred - pred))):.3g}): the model reads labels at prediction time"
        )
        ck = d / "model.pt"
        model.save(ck)
        loaded = type(model).load(ck)
        np.testing.assert_allclose(np.asarray(loaded.predict_rows(ds, rows)), pred, atol=1e-6, rtol=1e-6, err_msg="save → load changed predictions")
        np.testing.assert_allclose(np.asarray(loaded.predict_span_rows(ds, ep_rows)), offline_span, atol=1e-6, rtol=1e-6,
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
    return {"best_val_loss": report.best_val_loss, "start_val_loss": start_loss, "samples_per_s": report.samples_per_s}
