"""IMU error model: turns true body rates and specific force into what a real IMU reports.

Input: true samples at the simulator's rate ``fs`` (one per physics sub-step), shape (S, 6):
gyro x, y, z (rad/s, body frame) then accelerometer x, y, z (specific force R^T (a - g),
m/s^2, body frame). Output: the same shape and rate, as read by the host.

Error sources, in the order applied:

1. **Output data rate** ``rate_hz`` < fs: the sensor averages the true signal over each of
   its output periods (a boxcar anti-alias filter) and the host reads the latest output
   (zero-order hold onto the fs grid). ``rate_hz`` ≥ fs (or None): every sample.
2. **Bias**: a constant per episode, drawn N(0, bias_std) per axis at
   :meth:`ImuModel.begin_episode` (a fresh power-on; pessimistic for a fixed offset that
   could be calibrated once), plus a **random walk** with density ``bias_walk``
   (units/√s), advanced at every output sample.
3. **White noise**: per output sample σ = density · √(rate / 2) (noise bandwidth at
   Nyquist, consistent with the MPU-6050's 0.005 °/s/√Hz ↔ 0.05 °/s RMS at 100 Hz).
4. **Range**: clip to ± full scale. 5. **Quantisation**: round to the LSB.

Presets (:data:`PRESETS`; figures and sources from the earlier IMU-quality sweep):

* ``mpu6050`` (default) — InvenSense MPU-6000/6050 datasheet PS-MPU-6000A-00 rev 3.4,
  typical values: gyro rate noise density 0.005 °/s/√Hz, accelerometer 400 µg/√Hz;
  16-bit at ±500 °/s and ±8 g (LSB 0.0153 °/s, 0.244 mg). Bias: the datasheet's initial
  zero-rate offset (±20 °/s) is assumed removed by a stand-still calibration, leaving
  0.1 °/s; accelerometer offset 30 mg (datasheet zero-g ±50 mg X/Y, ±80 mg Z); bias walk
  0.002 °/s/√s and 0.1 mg/√s (assumptions, not in the datasheet). Sampled at fs.
* ``mpu6050_practice`` — the same part as found on hobby boards (the earlier IMU-quality sweep, "mpu6050_pr",
  an assumption, not a datasheet): gyro noise 3× datasheet (0.015 °/s/√Hz), turn-on gyro
  bias left uncalibrated at σ 3 °/s, 50 mg accelerometer offset, bias walk 0.02 °/s/√s and
  0.5 mg/√s, read at 100 Hz.
* ``hobby`` — ``mpu6050_practice`` read at 50 Hz through a 12-bit converter at ±2000 °/s and
  ±16 g (LSB 1 °/s, 7.8 mg; ADXL345-like), bias walk 0.2 °/s/√s and 5 mg/√s (the earlier IMU-quality sweep,
  "worst_50hz_all" without its vibration term).
* ``bmi088`` — Bosch BMI088 (BST-BMI088-DS001): gyro 0.014 °/s/√Hz, accelerometer
  175 µg/√Hz (commonly quoted figures, not re-verified against the datasheet's noise
  table); 16-bit at ±2000 °/s and ±12 g (LSB 0.061 °/s, 0.366 mg); bias after calibration
  0.1 °/s, 10 mg; bias walk 0.0005 °/s/√s and 0.02 mg/√s.
* ``ideal`` — no error at all.
"""

from __future__ import annotations

import math

import attrs
import numpy as np

DEG = math.pi / 180.0
#: Standard gravity, m/s^2 (for figures given in g).
G0 = 9.80665
MG = 1e-3 * G0
UG = 1e-6 * G0


@attrs.frozen
class ImuSpec:
    """Error model parameters (SI units). Zero disables a term; ``rate_hz`` None = fs."""

    rate_hz: float | None = None
    gyro_noise_density: float = 0.0  # rad/s/√Hz
    accel_noise_density: float = 0.0  # m/s^2/√Hz
    gyro_bias_std: float = 0.0  # rad/s
    accel_bias_std: float = 0.0  # m/s^2
    gyro_bias_walk: float = 0.0  # rad/s/√s
    accel_bias_walk: float = 0.0  # m/s^2/√s
    gyro_lsb: float = 0.0  # rad/s
    accel_lsb: float = 0.0  # m/s^2
    gyro_range: float = 0.0  # rad/s, 0 = unlimited
    accel_range: float = 0.0  # m/s^2, 0 = unlimited
    source: str = ""


_MPU_DS = ImuSpec(
    rate_hz=None,
    gyro_noise_density=0.005 * DEG, accel_noise_density=400 * UG,
    gyro_bias_std=0.1 * DEG, accel_bias_std=30 * MG,
    gyro_bias_walk=0.002 * DEG, accel_bias_walk=0.1 * MG,
    gyro_lsb=1000 * DEG / 65536, accel_lsb=16 * G0 / 65536,
    gyro_range=500 * DEG, accel_range=8 * G0,
    source="InvenSense PS-MPU-6000A-00 rev 3.4 (typical noise densities, 16-bit at ±500 °/s, ±8 g); "
    "calibrated gyro bias and bias walks assumed (the earlier IMU-quality sweep mpu6050_ds)",
)
_MPU_PR = attrs.evolve(
    _MPU_DS, rate_hz=100.0, gyro_noise_density=0.015 * DEG, gyro_bias_std=3 * DEG, accel_bias_std=50 * MG,
    gyro_bias_walk=0.02 * DEG, accel_bias_walk=0.5 * MG,
    source="MPU-6050 as on hobby boards (the earlier IMU-quality sweep mpu6050_pr, an assumption): 3x datasheet gyro noise, "
    "uncalibrated 3 °/s gyro bias, 50 mg accel offset, read at 100 Hz",
)
PRESETS: dict[str, ImuSpec] = {
    "ideal": ImuSpec(source="no error"),
    "mpu6050": _MPU_DS,
    "mpu6050_practice": _MPU_PR,
    "hobby": attrs.evolve(
        _MPU_PR, rate_hz=50.0, gyro_bias_walk=0.2 * DEG, accel_bias_walk=5 * MG,
        gyro_lsb=1 * DEG, accel_lsb=7.8 * MG, gyro_range=2000 * DEG, accel_range=16 * G0,
        source="mpu6050_practice at 50 Hz, 12-bit (1 °/s, 7.8 mg LSB), ±2000 °/s, ±16 g, strong bias walk "
        "(the earlier IMU-quality sweep worst_50hz_all without vibration)",
    ),
    "bmi088": ImuSpec(
        rate_hz=None,
        gyro_noise_density=0.014 * DEG, accel_noise_density=175 * UG,
        gyro_bias_std=0.1 * DEG, accel_bias_std=10 * MG,
        gyro_bias_walk=0.0005 * DEG, accel_bias_walk=0.02 * MG,
        gyro_lsb=4000 * DEG / 65536, accel_lsb=24 * G0 / 65536,
        gyro_range=2000 * DEG, accel_range=12 * G0,
        source="Bosch BST-BMI088-DS001 (16-bit, ±2000 °/s, ±12 g; noise densities are commonly quoted figures)",
    ),
}


def spec_from(preset: str = "mpu6050", **overrides) -> ImuSpec:
    """A preset with some fields replaced (None values are ignored)."""
    if preset not in PRESETS:
        from ..errors import ConfigError

        raise ConfigError(f"imu: unknown preset '{preset}'; known: {', '.join(PRESETS)}")
    changes = {k: v for k, v in overrides.items() if v is not None}
    return attrs.evolve(PRESETS[preset], **changes)


class ImuModel:
    """Stateful error model for one IMU at input rate ``fs`` (Hz)."""

    def __init__(self, spec: ImuSpec, fs: float):
        self.spec = spec
        self.fs = float(fs)
        self.rate = self.fs if spec.rate_hz is None or spec.rate_hz >= self.fs else float(spec.rate_hz)
        self._noise = np.array([spec.gyro_noise_density] * 3 + [spec.accel_noise_density] * 3) * math.sqrt(self.rate / 2)
        self._walk = np.array([spec.gyro_bias_walk] * 3 + [spec.accel_bias_walk] * 3) * math.sqrt(1.0 / self.rate)
        self._lsb = np.array([spec.gyro_lsb] * 3 + [spec.accel_lsb] * 3)
        self._range = np.array([spec.gyro_range] * 3 + [spec.accel_range] * 3)
        self._rng = np.random.default_rng(0)
        self._bias = np.zeros(6)
        self._n = 0  # input samples seen this episode
        self._acc = np.zeros(6)  # boxcar accumulator of the current output period
        self._acc_n = 0
        self._held = None

    def begin_episode(self, rng: np.random.Generator) -> None:
        s = self.spec
        self._rng = rng
        std = np.array([s.gyro_bias_std] * 3 + [s.accel_bias_std] * 3)
        self._bias = rng.standard_normal(6) * std
        self._n, self._acc, self._acc_n, self._held = 0, np.zeros(6), 0, None

    def _finish(self, x: np.ndarray) -> np.ndarray:
        """Bias walk, bias, white noise, range, quantisation for output samples x (N, 6)."""
        n = len(x)
        if self._walk.any():
            steps = self._rng.standard_normal((n, 6)) * self._walk
            bias = self._bias + np.cumsum(steps, axis=0)
            self._bias = bias[-1]
        else:
            bias = np.broadcast_to(self._bias, x.shape)
        y = x + bias
        if self._noise.any():
            y = y + self._rng.standard_normal((n, 6)) * self._noise
        rng_on = self._range > 0
        if rng_on.any():
            lim = np.where(rng_on, self._range, np.inf)
            y = np.clip(y, -lim, lim)
        q = self._lsb > 0
        if q.any():
            lsb = np.where(q, self._lsb, 1.0)
            y = np.where(q, np.round(y / lsb) * lsb, y)
        return y

    def measure(self, true: np.ndarray) -> np.ndarray:
        """Measured samples (S, 6) for true samples (S, 6) that follow the previous call's."""
        true = np.asarray(true, dtype=np.float64)
        if self.rate >= self.fs:
            self._n += len(true)
            return self._finish(true)
        out = np.empty_like(true)
        ratio = self.rate / self.fs
        for i, x in enumerate(true):
            self._acc += x
            self._acc_n += 1
            # a new output sample completes whenever floor(n * rate / fs) increments
            if math.floor((self._n + 1) * ratio) > math.floor(self._n * ratio):
                self._held = self._finish((self._acc / self._acc_n)[None])[0]
                self._acc[:] = 0.0
                self._acc_n = 0
            elif self._held is None:  # before the first output: the sensor reports its first sample
                self._held = self._finish(x[None])[0]
            out[i] = self._held
            self._n += 1
        return out
