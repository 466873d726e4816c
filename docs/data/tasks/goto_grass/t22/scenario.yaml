name: goto_grass
description: "MPC goto task (goals 1.5 m at 0\xB0, +30\xB0, \u221230\xB0) on the grass\
  \ terrain; self-models trained on all four textures"
seed: 0
simulator:
  plugin: dart
  dt: 0.004166666666666667
  substeps: 60
  frame_substeps:
  - 20
  - 30
  - 40
  - 50
  - 60
  settle_substeps: 120
  spawn_clearance: 0.001
  collision_detector: dart
  friction: 0.9
  torque_limit: 1.8
  torque_limits: null
  kv: 2.2
  max_joint_speed: 3.0
  joint_damping: 0.0
  action_scale: 1.0471975511965976
  fall_angle_deg: 30.0
  unstable_speed: 100.0
  ground_gray: 128
  ground_size: 400.0
  material_update_substeps: 1
  measure_torques: false
  robot:
    body_size:
    - 0.22
    - 0.28
    - 0.05
    body_mass: 1.04
    body_com_z: 0.0
    hip_position:
    - 0.11
    - 0.11
    link_lengths:
    - 0.08
    - 0.08
    - 0.18
    link_masses:
    - 0.085
    - 0.085
    - 0.07
    link_width: 0.025
    foot_radius: 0.015
    neutral_abduction: 0.17
    neutral_hip: 1.0
    neutral_knee: 1.383
    joint_limit: 1.25
  camera:
    width: 128
    height: 128
    vfov_deg: 42.0
    position:
    - 0.0
    - 0.14
    - 0.03
    pitch_down_deg: 41.0
    yaw_deg: 0.0
    roll_deg: 0.0
    sky_value: 230
    max_distance: 50.0
    antialias: true
    bands: 8
    pyramid_cache: 24
    enabled: true
  imu:
    preset: mpu6050
    rate_hz: null
    gyro_noise_density: null
    accel_noise_density: null
    gyro_bias_std: null
    accel_bias_std: null
    gyro_bias_walk: null
    accel_bias_walk: null
    gyro_lsb: null
    accel_lsb: null
    gyro_range: null
    accel_range: null
  damage:
    shank_scale: null
    frozen_joint: null
    weak_motor: null
  urdf: null
  joint_map: null
  camera_link: null
  base_link: null
  joint_neutral: null
  joint_scale: null
  forward_axis: +y
  effort_limits: true
  fall_height_fraction: null
textures:
- plugin: rug
  size: 2048
  texel_size: 0.0025
  cache_dir: null
  palette: 3
  fibre_contrast: 0.45
  fibre_wavelength: 0.006
  blotch_wavelength: 0.4
  fleck_density: 400.0
  fleck_length:
  - 0.004
  - 0.016
- plugin: grids
  size: 2048
  texel_size: 0.0025
  cache_dir: null
  cell_size: 0.128
  line_width: 0.008
  half_lines: true
  half_line_width: 0.003
  checker_contrast: 0.35
  wear: 0.05
- plugin: color_dots
  size: 2048
  texel_size: 0.0025
  cache_dir: null
  density: 40.0
  radius:
  - 0.015
  - 0.06
  saturation:
  - 0.65
  - 1.0
  value:
  - 0.45
  - 1.0
- plugin: grass
  size: 2048
  texel_size: 0.0025
  cache_dir: null
  blade_density: 2500.0
  blade_length:
  - 0.01
  - 0.04
  dry_fraction: 0.3
  patch_wavelength: 0.8
randomizers:
- plugin: texture_crop
  probability: 1.0
  low: 0.1
  high: 1.0
- plugin: texture_rotation
  probability: 1.0
  low: -3.141592653589793
  high: 3.141592653589793
- plugin: texture_translation
  probability: 1.0
  low: -3.0
  high: 3.0
- plugin: brightness
  probability: 0.5
  low: 0.1
  high: 10.0
  distribution: uniform
  at: train
- plugin: blur
  probability: 0.5
  kernel_min: 3
  kernel_max: 41
  sigma_min: 0.1
  sigma_max: 5.0
  at: train
- plugin: torque_limit
  probability: 1.0
  low: 1.5
  high: 2.0
  n_joints: 12
- plugin: position_noise
  probability: 1.0
  std: 0.05
- plugin: friction
  probability: 1.0
  low: 0.5
  high: 0.99
gait:
  plugin: cpg
  layout: trot
  inner_offsets: symmetric
  period: null
  mirror: false
  initial: null
  population: 20
  from_scratch: 4
  mutation: redraw
  mutation_std: 0.1
  mutate_coefficients: 1
models:
  action_only:
    plugin: action_only
    lr: 0.001
    lr_schedule: cosine
    weight_decay: 0.0
    batch_size: 128
    max_seconds: null
    eval_every_samples: null
    val_max_rows: 4000
    chunk_rows: 4096
    device: auto
    clip_sigma: 5.0
    aux_weight: 0.5
    span: 3
    span_weight: 1.0
    max_epochs: 40.0
    patience: 10
  imu_ekf:
    plugin: imu_ekf
    lr: 0.001
    lr_schedule: cosine
    weight_decay: 0.0
    batch_size: 128
    max_seconds: null
    eval_every_samples: null
    val_max_rows: 4000
    chunk_rows: 4096
    device: auto
    clip_sigma: 5.0
    aux_weight: 0.5
    span: 3
    span_weight: 1.0
    max_epochs: 40.0
    patience: 10
    ekf_q_att: 0.02
    ekf_q_v: 0.05
    ekf_r_acc: 1.5
    ekf_r_zv: 0.15
    ekf_block: 10
  cnn:
    plugin: cnn
    lr: 0.001
    lr_schedule: cosine
    batch_size: 128
    max_seconds: null
    patience: 8
    eval_every_samples: null
    val_max_rows: 4000
    chunk_rows: 4096
    device: auto
    clip_sigma: 5.0
    aux_weight: 0.5
    span: 3
    span_weight: 1.0
    preset: small
    input_size: null
    channels: null
    pair_dim: null
    emb_dim: null
    dropout: 0.1
    memory: []
    weight_decay: 0.01
    max_epochs: 6.0
    frames: real
    precision: auto
    augment: true
    base: action_only
  cnn_imu:
    plugin: cnn_imu
    lr: 0.001
    lr_schedule: cosine
    batch_size: 128
    max_seconds: null
    patience: 8
    eval_every_samples: null
    val_max_rows: 4000
    chunk_rows: 4096
    device: auto
    clip_sigma: 5.0
    aux_weight: 0.5
    span: 3
    span_weight: 1.0
    preset: small
    input_size: null
    channels: null
    pair_dim: null
    emb_dim: null
    dropout: 0.1
    memory: []
    weight_decay: 0.01
    max_epochs: 6.0
    frames: real
    precision: auto
    augment: true
    base: imu_ekf
planner:
  plugin: mpc
  mode: greedy
  candidates: 50
  sigma: 0.1
  include_nominal: false
  horizon: 1
  iterations: 3
  elites: 5
  momentum: 0.1
  min_sigma: 0.02
  temperature: 0.5
  warm_start: true
  action_cost: 2.0
tasks:
- plugin: goto
  distance: 1.5
  bearing: 0.0
  goal: null
  radius: 0.3
  stop_distance: 0.1
  settle_distance: 0.0
  progress_weight: 2.0
  a: 10.0
  label: goto_ahead
- plugin: goto
  distance: 1.5
  bearing: 30.0
  goal: null
  radius: 0.3
  stop_distance: 0.1
  settle_distance: 0.0
  progress_weight: 2.0
  a: 10.0
  label: goto_left30
- plugin: goto
  distance: 1.5
  bearing: -30.0
  goal: null
  radius: 0.3
  stop_distance: 0.1
  settle_distance: 0.0
  progress_weight: 2.0
  a: 10.0
  label: goto_right30
executor:
  plugin: local
  workers: null
  retries: 2
  inline: null
  max_tasks_per_child: null
stages:
  gait:
    generations: 4
    population: 20
    rollout_steps: 40
    rollout_episodes: 1
    wall_time_s: null
    objective: null
    reward_scale: 50.0
    gaits: {}
    fall_penalty: 1000.0
    verify_episodes: 20
    verify_steps: 56
    initial: null
  collect:
    episodes: 400
    max_steps: 100
    sigma: 0.2
    shards: null
    texture_seeds: 4
    holdout_texture_seeds: 1
    holdout_episodes: 8
    val_fraction: 0.1
    test_fraction: 0.2
    gait_mix: {}
  train:
    models: null
    threads: null
  evaluate:
    trajectory_steps: 56
  control:
    terrain: grass
    episodes: 20
    steps: 80
    controllers: null
    video: true
    score_on: span
    plan_gaits: all
    tilt_cost: 0.0
    goal_heading: 4.0
    heading: gyro
    plan_precision: fp32
  adapt:
    enabled: false
    damage: {}
    model: cnn
    episodes: 5
    steps: 56
    detect:
      monitor: open_loop
      statistic: cusum
      window: 5
      cusum_drift: 2.0
      calibration_quantile: 0.999
      threshold_margin: 1.5
    fine_tune:
      episodes: 20
      heldout_episodes: 4
      labels: odometry
      mode: full
      seconds: null
      epochs: 30.0
      lr: null
    regait:
      generations: 0
      population: null
      steps: 200
      episodes: 1
      sigma: 0.1
      fitness: odometry
  report:
    video_steps: 56
study:
  replicates: 1
  seed_space: confirmation
  share_dataset: true
  parallel: false
  bootstrap: 2000
  level: 0.95
