# Damage: left-hind inner (abduction) joint frozen at its neutral angle, as the reference's frozen_joint=[0]. Shares gait, data and models with forward_grass.yaml (the
# adapt stage alone runs anew): detect the mismatch with the robot's own odometry, collect
# a little data on the damaged robot, fine-tune the self-model, walk forward again.
# Method and measured figures: docs/adaptation.md.
extends: forward_grass.yaml
name: damage_frozen_joint_forward
description: "Forward on grass with a damaged robot (left-hind inner (abduction) joint frozen at its neutral angle, as the reference's frozen_joint=[0]): detection, adaptation, recovery"
stages:
  adapt:
    enabled: true
    damage:                 # merged into simulator: (dart's DamageConfig lives under its key 'damage')
      damage: {frozen_joint: 0}
    model: cnn
    episodes: 20             # per condition (calibration, intact, damaged, adapted), same seeds
    steps: 56
    detect:                 # the damage detector
      window: 8             # one gait period (8 control steps)
      statistic: cusum      # CUSUM of the squared standardised error: catches a bias and a wider spread
      calibration_quantile: 1.0
      threshold_margin: 1.5
    regait:                 # re-optimise the gait on the damaged robot before collecting its new data
      generations: 6        # (population: the gait stage's, stages.gait.population)
      fitness: odometry     # the gait objective on the robot's own odometry (privileged: the upper bound)
    fine_tune:              # new data on the damaged robot and fine-tuning on it
      episodes: 20
      heldout_episodes: 4
      labels: odometry
      mode: full
      seconds: 120
