"""Shared machinery of the learned self-models (core; no plugin imports).

Pure-numpy modules (importable anywhere, cheap):

* :mod:`.config` — the training fields every torch self-model shares (:class:`TrainFields`);
* :mod:`.normalization` — per-channel normalisation of targets and features (:class:`Normalizer`);
* :mod:`.batches` — a batch loader that reads straight from the memory-mapped dataset arrays;
* :mod:`.imu_features` — IMU chunk features and the attitude/velocity EKF (filterpy for the
  online path, a vectorised twin of it over episodes for datasets);
* :mod:`.curves` — learning-curve CSV / PNG / TensorBoard.

Torch modules (imported only by model plugins, when a model is built):

* :mod:`.checkpoint` — safe checkpoint save/load (``torch.load(weights_only=True)``);
* :mod:`.nets` — the action branch, the head and the composed self-model network;
* :mod:`.trainer` — the one training loop (:class:`~.trainer.Trainer`, :class:`~.trainer.Recipe`),
  run by both fitting and fine-tuning;
* :mod:`.torch_model` — :class:`~.torch_model.TorchSelfModel`, the shared fit/fine-tune/predict/
  online/save/load implementation (its batch source, loss and validation for the trainer);
* :mod:`.fine_tune` — the older function entry point of fine-tuning (calls the model's method).
"""
