# Every stage at tiny size, for CI (a few minutes on 2 cores). Not a result: a pipeline check.
extends: base.yaml
name: smoke
description: "Tiny end-to-end check of every stage"

models:               # mappings merge with base.yaml's: only the (epoch) budgets change
  action_only: {max_epochs: 20}
  imu_ekf: {max_epochs: 20}
  cnn: {max_epochs: 2}
  cnn_imu: {max_epochs: 2}

study: {replicates: 2, bootstrap: 200}   # exercises replicates and the paired comparisons

stages:
  gait: {generations: 1, population: 4, rollout_steps: 20, verify_episodes: 2, verify_steps: 12}
  collect: {episodes: 12, max_steps: 20, texture_seeds: 1, holdout_texture_seeds: 1, holdout_episodes: 4, shards: 2}
  control: {episodes: 2, steps: 8}
  adapt: {enabled: false}
