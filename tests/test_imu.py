"""IMU error model: each error source behaves as documented."""

import math

import numpy as np
import pytest

from egoframe.errors import ConfigError
from egoframe.sensors.imu import DEG, PRESETS, ImuModel, ImuSpec, spec_from

FS = 240.0


def _true(n=2400):
    t = np.arange(n) / FS
    x = np.zeros((n, 6))
    x[:, 0] = 0.5 * np.sin(2 * math.pi * 1.0 * t)
    x[:, 5] = 9.81
    return x


def test_ideal_is_exact():
    m = ImuModel(PRESETS["ideal"], FS)
    m.begin_episode(np.random.default_rng(0))
    x = _true()
    assert np.array_equal(m.measure(x), x)


def test_white_noise_std_matches_density():
    spec = ImuSpec(gyro_noise_density=0.01, accel_noise_density=0.002)
    m = ImuModel(spec, FS)
    m.begin_episode(np.random.default_rng(1))
    x = np.zeros((48000, 6))
    err = m.measure(x) - x
    want = np.array([0.01] * 3 + [0.002] * 3) * math.sqrt(FS / 2)
    assert np.allclose(err.std(axis=0), want, rtol=0.03)
    assert np.abs(err.mean(axis=0)).max() < 0.1 * want.max()


def test_bias_is_constant_per_episode_and_seeded():
    spec = ImuSpec(gyro_bias_std=0.05, accel_bias_std=0.3)
    m = ImuModel(spec, FS)
    x = np.zeros((100, 6))
    m.begin_episode(np.random.default_rng(3))
    a = m.measure(x)
    assert np.allclose(a, a[0]) and np.abs(a[0]).min() > 0
    m.begin_episode(np.random.default_rng(3))
    assert np.array_equal(m.measure(x), a)
    m.begin_episode(np.random.default_rng(4))
    assert not np.allclose(m.measure(x), a)
    # across many episodes the bias has the configured std
    b = []
    for s in range(400):
        m.begin_episode(np.random.default_rng(s))
        b.append(m.measure(x[:1])[0])
    assert np.allclose(np.std(b, axis=0), [0.05] * 3 + [0.3] * 3, rtol=0.15)


def test_bias_random_walk_grows_like_sqrt_time():
    spec = ImuSpec(gyro_bias_walk=0.01)
    ends = []
    for s in range(300):
        m = ImuModel(spec, FS)
        m.begin_episode(np.random.default_rng(s))
        ends.append(m.measure(np.zeros((2400, 6)))[-1, 0])  # after 10 s
    assert np.std(ends) == pytest.approx(0.01 * math.sqrt(10.0), rel=0.15)


def test_quantisation_and_range():
    spec = ImuSpec(gyro_lsb=0.01, accel_lsb=0.1, gyro_range=0.3, accel_range=20.0)
    m = ImuModel(spec, FS)
    m.begin_episode(np.random.default_rng(0))
    y = m.measure(_true())
    assert np.allclose(y[:, 0] / 0.01, np.round(y[:, 0] / 0.01), atol=1e-9)
    assert np.allclose(y[:, 5] / 0.1, np.round(y[:, 5] / 0.1), atol=1e-9)
    assert y[:, 0].max() <= 0.3 + 1e-12 and y[:, 0].min() >= -0.3 - 1e-12


def test_lower_rate_holds_boxcar_averages():
    spec = ImuSpec(rate_hz=40.0)
    m = ImuModel(spec, FS)
    m.begin_episode(np.random.default_rng(0))
    x = _true(240)
    y = np.concatenate([m.measure(x[:60]), m.measure(x[60:150]), m.measure(x[150:])])  # chunking does not matter
    changes = np.count_nonzero(np.diff(y[:, 0]))
    assert 38 <= changes <= 40  # 40 outputs per second
    # the output at the end of each 6-sample period is the mean of that period
    assert np.allclose(y[5::6, 0], x[:, 0].reshape(-1, 6).mean(axis=1))


def test_presets_are_documented():
    assert "PS-MPU-6000A-00" in PRESETS["mpu6050"].source
    assert PRESETS["mpu6050"].gyro_noise_density == pytest.approx(0.005 * DEG)
    assert PRESETS["bmi088"].gyro_noise_density == pytest.approx(0.014 * DEG)
    hobby = PRESETS["hobby"]
    assert hobby.rate_hz < FS and hobby.gyro_lsb == pytest.approx(1 * DEG)
    assert spec_from("mpu6050", gyro_bias_std=0.0).gyro_bias_std == 0.0
    with pytest.raises(ConfigError, match="mpu6050"):
        spec_from("mpu9999")
