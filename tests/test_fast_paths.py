"""The training fast paths compute what the slow ones did: block pooling, the cut blur kernel,
the standardisation, and the encoder precision setting (issue 15)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from egoframe_cnn.config import CnnConfig
from egoframe_cnn.model import CnnModel, _standardise, pool_frames
from egoframe_randomizers.config import BlurConfig
from egoframe_randomizers.randomizers import Blur, effective_kernel


@pytest.mark.parametrize("side,size", [(128, 64), (128, 32), (96, 32), (64, 64), (100, 64)])
def test_block_pooling_equals_the_float_mean(side, size):
    frames = np.random.default_rng(side + size).integers(0, 256, (3, 5, side, side), dtype=np.uint8)
    out = pool_frames(frames, size)
    if side % size:
        assert out is frames  # left to the encoder's adaptive pooling
        return
    k = side // size
    ref = frames.reshape(3, 5, size, k, size, k).mean(axis=(3, 5), dtype=np.float32) if k > 1 else frames
    assert out.dtype == ref.dtype
    np.testing.assert_array_equal(out, ref)


def test_the_cut_kernel_changes_no_pixel():
    import cv2

    rng = np.random.default_rng(0)
    frame = cv2.GaussianBlur(rng.integers(0, 256, (128, 128), dtype=np.uint8), (7, 7), 2.0)  # image-like, not white noise
    blur = Blur(BlurConfig())
    worst = 0
    for _ in range(40):
        values = blur.sample(rng)
        full = cv2.GaussianBlur(frame, (values["kernel"],) * 2, values["sigma"], borderType=cv2.BORDER_REFLECT_101)
        worst = max(worst, int(np.abs(blur.apply_frame(frame, values).astype(int) - full).max()))
    assert worst == 0  # measured: no pixel changed on 2,106 (kernel, σ) draws, white noise and smooth frames
    assert effective_kernel(41, 0.5) == 7 and effective_kernel(5, 4.0) == 5


def test_standardise_matches_torch_std():
    x = torch.rand(4, 5, 16, 16)
    ref = (x - x.mean(dim=(1, 2, 3), keepdim=True)) / (x.std(dim=(1, 2, 3), keepdim=True) + 1e-2)
    torch.testing.assert_close(_standardise(x, (1, 2, 3)), ref, rtol=1e-5, atol=1e-5)


def test_precision_setting_chooses_the_encoder_dtype():
    assert CnnModel(CnnConfig(precision="fp32")).encoder_dtype == torch.float32
    assert CnnModel(CnnConfig(precision="bf16")).encoder_dtype == torch.bfloat16
    assert CnnModel(CnnConfig()).encoder_dtype in (torch.float32, torch.bfloat16)  # auto: what the CPU computes natively
    with pytest.raises(Exception, match="precision"):
        CnnConfig(precision="fp8")


def test_auto_is_decided_at_fit_and_kept_in_the_checkpoint(tmp_path):
    from egoframe.testing.selfmodel import make_synthetic_dataset

    ds = make_synthetic_dataset(tmp_path / "d", episodes=4, steps=6, size=16, imu_samples=4)
    rows = np.arange(len(ds))
    m = CnnModel(CnnConfig(base=None, max_epochs=0.5, preset="small", input_size=16))
    m.fit(ds, rows, rows, seed=0)
    assert m.config.precision in ("bf16", "fp32")  # no longer "auto": the machine's answer, recorded
    m.save(tmp_path / "m.pt")
    assert CnnModel.load(tmp_path / "m.pt").config.precision == m.config.precision


def test_a_checkpoint_from_before_the_setting_runs_in_float32():
    assert CnnModel._checkpoint_config({"preset": "small"})["precision"] == "fp32"
    assert CnnModel._checkpoint_config({"precision": "bf16"})["precision"] == "bf16"


def test_the_bf16_plan_copy_follows_the_weights(tmp_path):
    """plan_precision bf16 plans through a bf16 copy of the heads, cast once: it must be rebuilt
    when the weights change (fine-tuning, a loaded state), never plan with stale weights."""
    from egoframe.control import SensedObservation
    from egoframe.testing.selfmodel import episode_observations, make_synthetic_dataset

    ds = make_synthetic_dataset(tmp_path / "d", episodes=3, steps=6, size=16, imu_samples=4)
    rows = np.arange(len(ds))
    m = CnnModel(CnnConfig(base=None, max_epochs=0.5, preset="small", input_size=16))
    m.fit(ds, rows, rows, seed=0)
    obs, acts, _ = episode_observations(ds, 0)
    cands = np.random.default_rng(0).uniform(-1, 1, (64, 12))

    def both():
        m.start_episode()
        m.observe(SensedObservation(obs[0]), acts[0])
        m.set_plan_precision("fp32")
        full = m.predict(cands)
        m.set_plan_precision("bf16")
        return full, m.predict(cands)

    full, low = both()
    spread = full.std(axis=0) + 1e-9
    assert np.median(np.abs(low - full) / spread) < 0.05
    assert not np.array_equal(low, full)  # the bf16 path ran (bf16 rounding shows)
    assert all(q.dtype == torch.bfloat16 for q in m._low_heads[2].parameters())
    with torch.no_grad():  # an in-place update, as an optimiser step makes
        for p in m.net.head.parameters():
            p.mul_(1.5)
    full2, low2 = both()
    assert not np.allclose(full2, full)
    assert np.median(np.abs(low2 - full2) / (full2.std(axis=0) + 1e-9)) < 0.05, "bf16 planned with the weights before the update"
    m.net.load_state_dict({k: v * 0.5 for k, v in m.net.state_dict().items()})
    full3, low3 = both()
    assert np.median(np.abs(low3 - full3) / (full3.std(axis=0) + 1e-9)) < 0.05, "bf16 planned with the weights before load_state_dict"
