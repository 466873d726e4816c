"""One trainer (egoframe/learn/trainer.py) for fitting and fine-tuning.

**Bit identity.** ``TorchSelfModel.fit`` and ``fine_tune`` used to have their own loops. The
two loops, as they were just before the trainer replaced them, are kept below verbatim
(``head_fit``: the body of ``TorchSelfModel.fit``; ``head_fine_tune``: the body of
``egoframe.learn.fine_tune.fine_tune``) and each case trains the same tiny model both ways:

* ``fit`` — the same seed gives the same checkpoint bytes, weights, predictions and fit report
  (timings aside) for action_only, imu_ekf and cnn (standalone with a random training
  augmentation, residual on action_only, with frame memory), and under a schedule that
  exercises the constant learning rate, weight decay, small batches, chunked reads,
  mid-epoch validation, early stopping and a fractional epoch budget;
* ``fine_tune`` — the same weights and predictions; the reported validation losses agree to
  ~1e-7 only: the old loop summed the span part of the validation loss as (masked mean ×
  count) in float32, the trainer validates with ``fit``'s definition (the masked sum). The
  checkpoint selection is the same.

Where the old fine-tuning loop read frames its own way (``dataset.context_frames``: no
frame memory, no ``frames`` control, no numpy pooling), it now uses the model's frame path:
a memory model fine-tunes instead of crashing, and a model whose frames are pooled differs
by float rounding (measured below).
"""

from __future__ import annotations

import concurrent.futures
import copy
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import attrs
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from egoframe.dataset import split_by_episode  # noqa: E402
from egoframe.interfaces.selfmodel import FitReport  # noqa: E402
from egoframe.learn import torch_model  # noqa: E402
from egoframe.learn.batches import epoch_batches, evenly_spaced  # noqa: E402
from egoframe.learn.curves import write_curve  # noqa: E402
from egoframe.learn.fine_tune import fine_tune as compat_fine_tune  # noqa: E402
from egoframe.learn.normalization import Normalizer  # noqa: E402
from egoframe.learn.span import span_targets  # noqa: E402
from egoframe.learn.trainer import FINE_TUNE_STREAM, FIT_STREAM, Recipe, Trainer, TrainingJob  # noqa: E402
from egoframe.testing.selfmodel import make_synthetic_dataset  # noqa: E402
from egoframe_baselines.config import ActionOnlyConfig, ImuEkfConfig  # noqa: E402
from egoframe_baselines.model import ActionOnlyModel, ImuEkfModel  # noqa: E402
from egoframe_cnn.config import CnnConfig  # noqa: E402
from egoframe_cnn.model import CnnModel  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TINY = {"input_size": 32, "channels": (4, 8, 8, 16), "pair_dim": 32, "emb_dim": 32, "max_seconds": None}


# ============================================================== the replaced loops, verbatim
# (the code below is a copy, kept unchanged as the reference — but for one import made absolute; do not "fix" it)
# fmt: off
def head_fit(self, dataset, train_rows, val_rows, *, seed: int, progress: Callable | None = None, log_dir: Path | None = None) -> FitReport:
    c = self.config
    train_rows = np.sort(np.asarray(train_rows, np.int64))
    val_rows = np.sort(np.asarray(val_rows, np.int64))
    if len(train_rows) == 0:
        raise ValueError("no training rows")
    if len(val_rows) == 0:
        val_rows = evenly_spaced(train_rows, min(len(train_rows), c.val_max_rows))
    val_rows = evenly_spaced(val_rows, c.val_max_rows)
    self.n_joints = int(dataset.action.shape[1])
    self._online_dt = self._control_dt(dataset)
    self._online_imu = None
    self.frame_shape = tuple(int(s) for s in dataset.frames.shape[1:])
    if getattr(c, "precision", None) == "auto":  # (bookkeeping added since: the resolved precision goes into the checkpoint)
        c = self.config = attrs.evolve(c, precision="bf16" if self.encoder_dtype == torch.bfloat16 else "fp32")
    if self.uses_ground:
        self.n_feet = int(dataset.foot_friction.shape[1])
    motion = np.asarray(dataset.motion[train_rows], np.float64)
    self.y_norm = Normalizer.fit(motion)
    if self.span > 1:
        tr_s, tr_s_m = span_targets(dataset, train_rows, self.span)
        va_s, va_s_m = span_targets(dataset, val_rows, self.span)
        if not tr_s_m.any():
            raise ValueError(f"span {self.span}: no training row has {self.span} consecutive steps in its episode")
        self.s_norm = Normalizer.fit(tr_s[tr_s_m].astype(np.float64))
        tr_s, va_s = self.s_norm.apply(tr_s), self.s_norm.apply(va_s)
        tr_s_m, va_s_m = tr_s_m.astype(np.float32), va_s_m.astype(np.float32)
    else:
        self.s_norm = None
        tr_s = tr_s_m = va_s = va_s_m = None
    if self.vec_dim:
        self.v_norm = Normalizer.fit(self._obs_features(dataset)[np.asarray(dataset.row_obs[train_rows])], clip=c.clip_sigma)
    tr = self._row_inputs(dataset, train_rows)
    va = self._row_inputs(dataset, val_rows)
    tr_y = self.y_norm.apply(dataset.motion[train_rows])
    va_y = self.y_norm.apply(dataset.motion[val_rows])
    tr_aux = self.y_norm.apply(dataset.prev_motion[train_rows])
    tr_aux_m = np.asarray(dataset.prev_valid[train_rows], np.float32)

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed) % (2**63))
        self.net = self._build_net()
        n_params = sum(p.numel() for p in self.net.parameters())
        opt = torch.optim.AdamW(self.net.parameters(), lr=c.lr, weight_decay=c.weight_decay)
        rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**32), 0x464954]))
        # augmentation draws run in the prefetch thread, batch order in this one: own generators
        aug_rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**32), 0x415547]))
        n = len(train_rows)
        total = max(1, int(math.ceil(c.max_epochs * n)))
        eval_every = c.eval_every_samples or min(n, 20000)
        t0 = time.perf_counter()
        train_time = 0.0
        seen = 0
        curve: list[tuple[float, float, float, float]] = []
        va_targets = (va_y, va_s, va_s_m)
        best = self._val_loss(dataset, val_rows, va, va_targets)
        best_state = copy.deepcopy(self.net.state_dict())
        curve.append((0.0, 0.0, float("nan"), best))
        bad = 0
        stopped = "epochs"
        run_loss, run_n = 0.0, 0
        next_eval = eval_every
        pool = concurrent.futures.ThreadPoolExecutor(1) if self.uses_frames else None

        def frames_of(rows):
            return self._prepare_frames(self._augment(self._read_frames(dataset, rows), aug_rng)) if self.uses_frames else None

        def batches():
            while True:
                for b in epoch_batches(train_rows, c.batch_size, c.chunk_rows, rng):
                    yield b

        gen = batches()
        b = next(gen)
        fut = pool.submit(frames_of, b) if pool else None
        done = False
        while not done:
            frames = fut.result() if pool else None
            rows_b = b
            b = next(gen)
            if pool:
                fut = pool.submit(frames_of, b)
            pos = np.searchsorted(train_rows, rows_b)
            ts = time.perf_counter()
            frac = seen / total
            if c.max_seconds:
                frac = max(frac, (ts - t0) / c.max_seconds)
            lr = c.lr * (0.5 * (1 + math.cos(math.pi * min(frac, 1.0))) if c.lr_schedule == "cosine" else 1.0)
            for g in opt.param_groups:
                g["lr"] = lr
            self.net.train()
            out, emb = self._forward(
                frames, None if tr["vec"] is None else tr["vec"][pos], tr["act"][pos], None if tr["extra"] is None else tr["extra"][pos]
            )
            loss = torch.mean((out[:, :6] - self._t(tr_y[pos])) ** 2)
            total_loss = loss
            if tr_s is not None:
                total_loss = total_loss + c.span_weight * self._span_loss(out, tr_s[pos], tr_s_m[pos])
            aux = self.net.aux(emb, self._t(tr["act"][pos, : self.n_joints])) if self.uses_frames else None
            if aux is not None:
                m = self._t(tr_aux_m[pos])
                aux_l = (((aux - self._t(tr_aux[pos])) ** 2).mean(dim=1) * m).sum() / m.sum().clamp(min=1.0)
                total_loss = total_loss + c.aux_weight * aux_l
            opt.zero_grad(set_to_none=True)
            total_loss.backward()
            opt.step()
            train_time += time.perf_counter() - ts
            seen += len(rows_b)
            run_loss += float(loss.detach()) * len(rows_b)
            if not math.isfinite(float(total_loss.detach())):
                raise ValueError(f"{type(self).__name__}: non-finite training loss at epoch {seen / max(n, 1):.2f} ({seen} samples seen); check the dataset's labels and the learning rate")
            run_n += len(rows_b)
            out_of_time = c.max_seconds is not None and time.perf_counter() - t0 >= c.max_seconds
            if seen >= next_eval or seen >= total or out_of_time:
                next_eval += eval_every
                v = self._val_loss(dataset, val_rows, va, va_targets)
                el = time.perf_counter() - t0
                curve.append((float(seen), el, run_loss / max(run_n, 1), v))
                run_loss, run_n = 0.0, 0
                if v < best:
                    best, bad = v, 0
                    best_state = copy.deepcopy(self.net.state_dict())
                else:
                    bad += 1
                if progress is not None:
                    progress({"samples": float(seen), "seconds": el, "train_loss": curve[-1][2], "val_loss": v, "best_val_loss": best, "fraction": min(1.0, max(seen / total, el / c.max_seconds if c.max_seconds else 0))})
                if bad >= c.patience:
                    stopped, done = "early_stopping", True
            if seen >= total:
                done = True
            elif out_of_time:
                stopped, done = "wall_clock", True
        if pool:
            fut.result()
            pool.shutdown()
        self.net.load_state_dict(best_state)
        self.net.eval()
    elapsed = time.perf_counter() - t0
    self.start_episode()
    report = FitReport(
        best_val_loss=float(best),
        epochs=seen / n,
        samples_seen=int(seen),
        train_seconds=elapsed,
        samples_per_s=seen / max(train_time, 1e-9),
        curve=tuple(curve),
        info={"device": str(self.device), "parameters": int(n_params), "train_rows": int(n), "val_rows": int(len(val_rows)), "stopped_by": stopped, "lr": c.lr},
    )
    if log_dir is not None:
        write_curve(Path(log_dir), curve, title=f"{self.name or type(self).__name__}")
    return report


def head_fine_tune(model, dataset, train_rows, val_rows, *, mode: str, seconds: float | None, epochs: float, seed: int, lr: float | None) -> dict[str, Any]:
    """Continue training ``model`` (a TorchSelfModel) from its current weights.

    Adam from the current weights, the model's own normalisation kept, the model's batch
    size, the budget ``seconds`` / ``epochs`` (whichever ends first); validation before the
    first step and after every epoch, the best checkpoint kept (so it is never worse than the
    unadapted model on the validation labels). A model with span targets keeps learning both
    halves, the span labels composed from the new rows' own step labels, with the loss of
    :meth:`TorchSelfModel.fit`. ``mode="head"`` freezes the visual encoder
    (``net.encoder``, kept in eval mode); a model without an encoder then trains only its head.
    """
    import torch

    net = model.net
    c = model.config
    train_rows = np.sort(np.asarray(train_rows, np.int64))
    val_rows = np.sort(np.asarray(val_rows, np.int64))
    if len(val_rows) == 0:
        val_rows = train_rows
    has_enc = getattr(net, "encoder", None) is not None
    if mode == "head":
        trainable = [(n, p) for n, p in net.named_parameters() if (not n.startswith("encoder.")) if has_enc or n.startswith("head.")]
    else:
        trainable = list(net.named_parameters())
    names = {n for n, _ in trainable}
    for n, p in net.named_parameters():
        p.requires_grad_(n in names)
    params = [p for _, p in trainable]
    lr = float(lr if lr is not None else getattr(c, "lr", 1e-3))
    bs = int(getattr(c, "batch_size", 128))
    tr = model._row_inputs(dataset, train_rows)
    va = model._row_inputs(dataset, val_rows)
    y_tr = model.y_norm.apply(np.asarray(dataset.motion[train_rows]))
    y_va = model.y_norm.apply(np.asarray(dataset.motion[val_rows]))
    if model.span > 1:
        from egoframe.learn.span import span_targets  # (the one edit: this import was relative)

        s_tr, m_tr = span_targets(dataset, train_rows, model.span)
        s_va, m_va = span_targets(dataset, val_rows, model.span)
        s_tr, s_va = model.s_norm.apply(s_tr), model.s_norm.apply(s_va)
        m_tr, m_va = m_tr.astype(np.float32), m_va.astype(np.float32)
    span_w = float(getattr(c, "span_weight", 0.0)) if model.span > 1 else 0.0
    uses_frames = bool(getattr(model, "uses_frames", False))

    def sl(d, idx):
        return {k: (None if v is None else v[idx]) for k, v in d.items()}

    def frames(rows):
        return dataset.context_frames(rows) if uses_frames else None

    @torch.no_grad()
    def val_loss() -> float:
        net.eval()
        tot = span_tot = 0.0
        for lo in range(0, len(val_rows), 512):
            idx = np.arange(lo, min(lo + 512, len(val_rows)))
            inp = sl(va, idx)
            out, _ = model._forward(frames(val_rows[idx]), inp["vec"], inp["act"], inp["extra"])
            tot += float(((out[:, :6] - torch.as_tensor(np.ascontiguousarray(y_va[idx]), device=out.device)) ** 2).mean(dim=1).sum())
            if span_w:
                span_tot += float(model._span_loss(out, s_va[idx], m_va[idx])) * float(m_va[idx].sum())
        loss = tot / max(len(val_rows), 1)
        if span_w:
            loss += span_w * span_tot / max(float(m_va.sum()), 1.0)
        return loss

    t0 = time.perf_counter()
    curve = []
    best = val_loss()
    initial = best
    best_state = copy.deepcopy(net.state_dict())
    curve.append((0, 0.0, best))
    seen = 0
    ep = 0
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**32), 0x46544E]))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed) % (2**63))
        opt = torch.optim.Adam(params, lr=lr)
        stopped = "epochs"
        while ep < epochs:
            net.train()
            if has_enc and mode == "head":
                net.encoder.eval()
            perm = rng.permutation(len(train_rows))
            for lo in range(0, len(perm), bs):
                idx = np.sort(perm[lo : lo + bs])
                inp = sl(tr, idx)
                out, _ = model._forward(frames(train_rows[idx]), inp["vec"], inp["act"], inp["extra"])
                loss = torch.mean((out[:, :6] - torch.as_tensor(np.ascontiguousarray(y_tr[idx]), device=out.device)) ** 2)
                if span_w:
                    loss = loss + span_w * model._span_loss(out, s_tr[idx], m_tr[idx])
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                seen += len(idx)
                if seconds is not None and time.perf_counter() - t0 >= seconds:
                    stopped = "wall_clock"
                    break
            ep += 1
            v = val_loss()
            curve.append((seen, time.perf_counter() - t0, v))
            if v < best:
                best, best_state = v, copy.deepcopy(net.state_dict())
            if stopped == "wall_clock":
                break
    net.load_state_dict(best_state)
    for p in net.parameters():
        p.requires_grad_(True)
    net.eval()
    model.start_episode()
    return {
        "method": f"torch ({mode})",
        "trainable_parameters": int(sum(p.numel() for p in params)),
        "lr": lr,
        "epochs": ep,
        "samples_seen": int(seen),
        "stopped_by": stopped,
        "val_loss_before": float(initial),
        "val_loss_best": float(best),
        "curve": curve,
    }

# fmt: on
# ============================================================== end of the verbatim copies


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_synthetic_dataset(tmp_path_factory.mktemp("trainer") / "data", episodes=8, steps=12, size=32)


@pytest.fixture(scope="module")
def split(ds):
    return split_by_episode(ds, val_fraction=0.25, test_fraction=0.25, seed=0)


class RandomInvert:
    """A training augmentation that draws from its generator for every frame."""

    name, moment, probability, training_augmentation = "invert", "frame", 0.5, True

    def sample(self, rng):
        return {"k": float(rng.random())}

    def apply_frame(self, frame, values):
        return (255 - frame) if values["k"] > 0.5 else frame


@pytest.fixture(scope="module")
def action_base(ds, split):
    m = ActionOnlyModel(ActionOnlyConfig(max_epochs=3))
    m.fit(ds, split.train, split.val, seed=0)
    m.name = "action_only"
    return m


def _cnn_augmented():
    m = CnnModel(CnnConfig(max_epochs=1, lr=3e-3, **{**TINY, "base": None}))
    m.set_training_augmentation([RandomInvert()])
    return m


FIT_CASES = {
    "action_only": lambda base: ActionOnlyModel(ActionOnlyConfig(max_epochs=3)),
    "action_only_schedule": lambda base: ActionOnlyModel(ActionOnlyConfig(
        max_epochs=2.5, lr=0.05, batch_size=16, chunk_rows=20, lr_schedule="constant", eval_every_samples=20, patience=1, weight_decay=0.01)),
    "action_only_fractional": lambda base: ActionOnlyModel(ActionOnlyConfig(max_epochs=1.7, batch_size=16, chunk_rows=20, eval_every_samples=30)),
    "imu_ekf": lambda base: ImuEkfModel(ImuEkfConfig(max_epochs=2)),
    "cnn_augmented": lambda base: _cnn_augmented(),
    "cnn_residual": lambda base: _with_base(CnnModel(CnnConfig(max_epochs=1, **TINY)), base),
    "cnn_memory": lambda base: CnnModel(CnnConfig(max_epochs=1, memory=(2,), **{**TINY, "base": None})),
}


def _with_base(model, base):
    model.set_base(base)
    return model


def _report_fields(rep: FitReport) -> tuple:
    # encoder_dtype: recorded since the encoder's precision became a setting (the old loop predates it)
    info = {k: v for k, v in rep.info.items() if k != "encoder_dtype"}
    return (rep.best_val_loss, rep.epochs, rep.samples_seen, repr([(r[0], r[2], r[3]) for r in rep.curve]), info)


def _same_weights(a, b) -> bool:
    sa, sb = a.net.state_dict(), b.net.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.mark.parametrize("case", list(FIT_CASES))
def test_fit_is_bit_identical_to_the_loop_it_replaced(case, ds, split, action_base, tmp_path):
    ref = FIT_CASES[case](action_base)
    ref_report = head_fit(ref, ds, split.train, split.val, seed=3)
    new = FIT_CASES[case](action_base)
    new_report = new.fit(ds, split.train, split.val, seed=3)
    assert _same_weights(ref, new)
    rows = np.arange(len(ds))
    np.testing.assert_array_equal(new.predict_rows(ds, rows), ref.predict_rows(ds, rows))
    np.testing.assert_array_equal(new.predict_span_rows(ds, rows), ref.predict_span_rows(ds, rows))
    assert _report_fields(new_report) == _report_fields(ref_report)
    (tmp_path / "ref").mkdir()
    (tmp_path / "new").mkdir()
    ref.save(tmp_path / "ref" / "model.pt")
    new.save(tmp_path / "new" / "model.pt")
    assert (tmp_path / "new" / "model.pt").read_bytes() == (tmp_path / "ref" / "model.pt").read_bytes()
    if case == "action_only_schedule":
        assert new_report.info["stopped_by"] == "early_stopping"  # the case exercises early stopping
    if case == "action_only_fractional":
        assert 1.7 <= new_report.epochs < 1.7 + 16 / len(split.train)  # stops mid-epoch, after the batch that spends the budget


FT_CASES = {  # (model, fine-tuning arguments)
    "action_only_full": ("action_only", {"mode": "full", "max_epochs": 3, "seed": 1}),
    "action_only_head": ("action_only", {"mode": "head", "max_epochs": 2.5, "seed": 2, "lr": 3e-3}),
    "action_only_no_span_weight": ("action_only_sw0", {"mode": "full", "max_epochs": 2, "seed": 4}),
    "cnn_full": ("cnn", {"mode": "full", "max_epochs": 2, "seed": 1}),
    "cnn_head": ("cnn", {"mode": "head", "max_epochs": 2, "seed": 1}),
    "cnn_residual_full": ("cnn_residual", {"mode": "full", "max_epochs": 1, "seed": 3}),
}


@pytest.fixture(scope="module")
def fitted(ds, split, action_base, tmp_path_factory):
    """Checkpoints of fitted models to fine-tune (each case loads two fresh copies)."""
    d = tmp_path_factory.mktemp("fitted")
    models = {
        "action_only": action_base,
        "action_only_sw0": ActionOnlyModel(ActionOnlyConfig(max_epochs=2, span_weight=0.0)),
        "cnn": CnnModel(CnnConfig(max_epochs=1, lr=3e-3, **{**TINY, "base": None})),
        "cnn_residual": _with_base(CnnModel(CnnConfig(max_epochs=1, **TINY)), action_base),
        "cnn_pooled": CnnModel(CnnConfig(max_epochs=1, **{**TINY, "base": None, "input_size": 16, "precision": "fp32"})),
        "cnn_memory": CnnModel(CnnConfig(max_epochs=1, memory=(2,), **{**TINY, "base": None})),
    }
    out = {}
    for key, m in models.items():
        if m.net is None:
            m.fit(ds, split.train, split.val, seed=0)
        m.save(d / f"{key}.pt")
        out[key] = (type(m), d / f"{key}.pt")
    return out


def _ft_rows(split):
    cut = len(split.test) // 2 + 5
    return split.test[:cut], split.test[cut:]


@pytest.mark.parametrize("case", list(FT_CASES))
def test_fine_tune_matches_the_loop_it_replaced(case, ds, split, fitted):
    key, kw = FT_CASES[case]
    cls, path = fitted[key]
    rows, val_rows = _ft_rows(split)
    ref, new = cls.load(path), cls.load(path)
    old = {"mode": kw["mode"], "seconds": None, "epochs": kw["max_epochs"], "seed": kw["seed"], "lr": kw.get("lr")}
    ref_info = head_fine_tune(ref, ds, rows, val_rows, **old)
    new_info = new.fine_tune(ds, rows, val_rows, **kw)
    assert _same_weights(ref, new)
    all_rows = np.arange(len(ds))
    np.testing.assert_array_equal(new.predict_rows(ds, all_rows), ref.predict_rows(ds, all_rows))
    np.testing.assert_array_equal(new.predict_span_rows(ds, all_rows), ref.predict_span_rows(ds, all_rows))
    assert new_info.keys() == ref_info.keys()
    for k in ("method", "trainable_parameters", "lr", "epochs", "samples_seen", "stopped_by"):
        assert new_info[k] == ref_info[k], k
    # the validation loss is fit's definition now: the same to float32 rounding of the span term
    assert new_info["val_loss_before"] == pytest.approx(ref_info["val_loss_before"], rel=1e-6)
    assert new_info["val_loss_best"] == pytest.approx(ref_info["val_loss_best"], rel=1e-6)
    assert [r[0] for r in new_info["curve"]] == [r[0] for r in ref_info["curve"]]
    np.testing.assert_allclose([r[2] for r in new_info["curve"]], [r[2] for r in ref_info["curve"]], rtol=1e-6)
    assert new_info["val_loss_best"] <= new_info["val_loss_before"]


def test_the_compatibility_function_calls_the_method(ds, split, fitted):
    cls, path = fitted["action_only"]
    rows, val_rows = _ft_rows(split)
    a, b = cls.load(path), cls.load(path)
    ia = compat_fine_tune(a, ds, rows, val_rows, mode="head", seconds=None, epochs=2, seed=5, lr=None)
    ib = b.fine_tune(ds, rows, val_rows, mode="head", max_seconds=None, max_epochs=2, seed=5, lr=None)
    assert _same_weights(a, b)
    assert {k: v for k, v in ia.items() if k != "curve"} == {k: v for k, v in ib.items() if k != "curve"}


def test_fine_tuning_now_reads_frames_as_the_model_does(ds, split, fitted):
    """The old loop fed ``dataset.context_frames``: a memory model crashed, a pooled model saw
    frames pooled by the encoder instead of in numpy (float rounding apart, the same)."""
    rows, val_rows = _ft_rows(split)
    cls, path = fitted["cnn_memory"]
    with pytest.raises(RuntimeError, match="shapes cannot be multiplied"):
        head_fine_tune(cls.load(path), ds, rows, val_rows, mode="full", seconds=None, epochs=1, seed=1, lr=None)
    m = cls.load(path)
    info = m.fine_tune(ds, rows, val_rows, mode="full", max_epochs=1, seed=1)
    assert info["val_loss_best"] <= info["val_loss_before"] and np.all(np.isfinite(m.predict_rows(ds, rows)))

    cls, path = fitted["cnn_pooled"]
    ref, new = cls.load(path), cls.load(path)
    head_fine_tune(ref, ds, rows, val_rows, mode="full", seconds=None, epochs=2, seed=1, lr=None)
    new.fine_tune(ds, rows, val_rows, mode="full", max_epochs=2, seed=1)
    diff = np.abs(new.predict_rows(ds, np.arange(len(ds))) - ref.predict_rows(ds, np.arange(len(ds))))
    assert diff.max() < 1e-6  # measured: 1.5e-9 (numpy vs torch average pooling, float32; bf16 would round the difference up)


def test_fit_and_fine_tune_run_the_one_trainer(ds, split, monkeypatch):
    recipes = []

    class Recording(Trainer):
        def run(self, make_job, *, seed, progress=None):
            recipes.append(self.recipe)
            return super().run(make_job, seed=seed, progress=progress)

    monkeypatch.setattr(torch_model, "Trainer", Recording)
    m = ActionOnlyModel(ActionOnlyConfig(max_epochs=1, weight_decay=0.01))
    m.fit(ds, split.train, split.val, seed=0)
    m.fine_tune(ds, split.test, split.test, max_epochs=1.5, lr=2e-3)
    fit_r, ft_r = recipes
    assert (fit_r.optimizer, fit_r.weight_decay, fit_r.lr_schedule, fit_r.batch_order, fit_r.patience, fit_r.seed_tag) == \
        ("adamw", 0.01, "cosine", "chunks", m.config.patience, FIT_STREAM)
    assert (ft_r.optimizer, ft_r.weight_decay, ft_r.lr_schedule, ft_r.batch_order, ft_r.patience, ft_r.seed_tag, ft_r.epochs, ft_r.lr) == \
        ("adam", 0.0, "constant", "permutation", None, FINE_TUNE_STREAM, 2.0, 2e-3)


def test_fine_tune_rejects_an_unknown_mode(ds, split, fitted):
    cls, path = fitted["action_only"]
    with pytest.raises(ValueError, match="'full' or 'head'"):
        cls.load(path).fine_tune(ds, split.test, split.test, mode="encoder")


# ------------------------------------------------------------------ the trainer on a toy job
def _toy_job(losses=None, val=None, name="toy"):
    """A 1-parameter job; ``losses``/``val``: iterators of values to report instead of the real ones."""
    module = torch.nn.Linear(1, 1, bias=False)
    rows = np.arange(10)
    x = torch.linspace(-1, 1, 10)[:, None]

    def loss(rows_b, pos, prepared):
        l_ = ((module(x[pos]) - 2 * x[pos]) ** 2).mean()
        if losses is not None:
            l_ = l_ * 0 + next(losses)
        return l_, l_

    def validate():
        with torch.no_grad():
            v = float(((module(x) - 2 * x) ** 2).mean())
        return next(val) if val is not None else v

    return TrainingJob(module=module, parameters=list(module.parameters()), rows=rows, loss=loss, validate=validate, name=name)


def test_trainer_trains_keeps_the_best_and_leaves_the_callers_rng_alone():
    state = torch.random.get_rng_state()
    r = Trainer(Recipe(epochs=20, lr=0.1, batch_size=5, lr_schedule="constant")).run(_toy_job, seed=0)
    assert torch.equal(torch.random.get_rng_state(), state)
    assert r.best_val_loss < 0.1 * r.initial_val_loss and r.samples_seen == 200 and r.epochs == 20 and r.stopped_by == "epochs"
    assert len(r.curve) == 21 and math.isnan(r.curve[0][2])  # candidate 0, then once per epoch


def test_trainer_stops_early_by_wall_clock_and_on_an_empty_budget():
    worse = iter([1.0] + [2.0] * 100)
    r = Trainer(Recipe(epochs=50, lr=0.1, batch_size=5, patience=3)).run(lambda: _toy_job(val=worse), seed=0)
    assert r.stopped_by == "early_stopping" and r.samples_seen == 30 and r.best_val_loss == 1.0
    r = Trainer(Recipe(epochs=50, lr=0.1, batch_size=5, max_seconds=1e-9)).run(_toy_job, seed=0)
    assert r.stopped_by == "wall_clock" and r.samples_seen == 5
    r = Trainer(Recipe(epochs=0, lr=0.1, batch_size=5)).run(_toy_job, seed=0)
    assert r.samples_seen == 0 and r.best_val_loss == r.initial_val_loss and len(r.curve) == 1


def test_trainer_non_finite_loss_raises_or_keeps_the_best_state():
    with pytest.raises(ValueError, match="toy: non-finite training loss at epoch 0.50"):
        Trainer(Recipe(epochs=2, lr=0.1, batch_size=5)).run(lambda: _toy_job(losses=iter([float("nan")] * 10)), seed=0)
    holder = {}

    def make():
        holder["job"] = _toy_job(losses=iter([float("nan")] * 10))
        holder["w0"] = holder["job"].module.weight.detach().clone()
        return holder["job"]

    r = Trainer(Recipe(epochs=2, lr=0.1, batch_size=5, raise_on_nonfinite=False)).run(make, seed=0)
    assert r.samples_seen == 20 and torch.equal(holder["job"].module.weight, holder["w0"])  # NaN steps: the initial state kept


@pytest.mark.parametrize("bad, message", [
    ({"lr_schedule": "linear"}, "lr_schedule"),
    ({"optimizer": "sgd"}, "optimizer"),
    ({"batch_order": "sequential"}, "batch_order"),
    ({"optimizer": "adam", "weight_decay": 0.1}, "weight_decay"),
])
def test_recipe_refuses_unknown_options(bad, message):
    with pytest.raises(ValueError, match=message):
        Recipe(epochs=1, lr=1e-3, batch_size=4, **bad)
