# The shared base of the terrain × task scenarios: the reference system's setup
# (DESIGN.md §4). A scenario `extends:` this file and overrides what differs.
name: base
description: "Reference setup: DART quadruped, 4 textures mixed, Table 1 randomization, CPG gait, 4 self-models, greedy MPC"
seed: 0

simulator:
  plugin: dart

textures:          # the dataset mixes the four textures, as the reference's did
  - plugin: rug
  - plugin: grids
  - plugin: color_dots
  - plugin: grass

randomizers:       # supplement Table 1, each row with its own range as default
  - plugin: texture_crop
  - plugin: texture_rotation
  - plugin: texture_translation
  - plugin: brightness
  - plugin: blur
  - plugin: torque_limit
  - plugin: position_noise
  - plugin: friction

gait:
  plugin: cpg

models:
  action_only: {plugin: action_only}
  imu_ekf: {plugin: imu_ekf}
  cnn: {plugin: cnn}
  cnn_imu: {plugin: cnn_imu}

planner:           # greedy sampling MPC, 50 candidates around the gait, scored on the models' 3-step
  plugin: mpc      # span motion (stages.control.score_on); σ 0.1 and a cost on the deviation from
  sigma: 0.1       # the gait instead of the reference's σ 0.2 / no cost: measured in docs/control.md
  action_cost: 2.0

tasks:
  - plugin: forward

executor:
  plugin: local

stages:
  gait: {generations: 4, rollout_steps: 200}
  collect: {episodes: 400, max_steps: 100, sigma: 0.2}
  control: {episodes: 20, steps: 56}   # 5 episodes leave a standard error (~1) as large as the differences between controllers
