# The study behind the README's figures: is the camera worth anything, and does it make the
# robot walk better? Three replicates (independent training seeds and fresh control episodes
# each) of every self-model, the vision controls (shuffled and blank frames, no augmentation)
# and the floors (joint encoders, ridge), on one shared gait and dataset; every comparison is
# a paired difference with a 95 % bootstrap interval and a verdict (report.md, study.md).
#
# Size: 120 collected episodes (≈ 11 k steps) instead of the main job's 400, so that the whole
# study (3 × 9 trainings) fits well inside 45 min on the 2-core machine (18 min measured); the models keep the main
# job's epoch budgets. docs/results.md gives its wall time and peak memory.
extends: forward_grass.yaml
name: study_forward_grass
description: "3 replicates of the forward-on-grass pipeline with vision controls and floors, paired intervals"

models:
  cnn_shuffled: {plugin: cnn, frames: shuffled}   # trained exactly as cnn, frames of another episode
  cnn_blank: {plugin: cnn, frames: blank}         # trained exactly as cnn, all-zero frames
  cnn_noaug: {plugin: cnn, augment: false}        # cnn without training-time frame augmentation
  proprio: {plugin: proprio}                      # joint encoder readings + actions
  ridge: {plugin: ridge}                          # closed-form linear floor (actions, IMU features, joints)

stages:
  collect: {episodes: 120}
  control:
    controllers: [open_loop, mpc+action_only, mpc+imu_ekf, mpc+cnn, mpc+cnn_imu]

study:
  replicates: 3
