"""Egocentric visual self-models: ``cnn`` (pure vision + actions) and ``cnn_imu`` (a visual
residual on a trained, frozen IMU model)."""
