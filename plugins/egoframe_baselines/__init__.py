"""Baseline self-models: ``action_only`` and ``imu_ekf``."""
