# Damage: right-hind shank shortened to 35 %. Shares gait, data and models with forward_grass.yaml (the
# adapt stage alone runs anew): detect the mismatch with the robot's own odometry, collect
# a little data on the damaged robot, fine-tune the self-model, walk forward again.
# Method and measured figures: docs/adaptation.md.
extends: forward_grass.yaml
name: damage_shank35_forward
description: "Forward on grass with a damaged robot (right-hind shank shortened to 35 %): detection, adaptation, recovery"
stages:
  adapt:
    enabled: true
    damage:                 # merged into simulator: (dart's DamageConfig lives under its key 'damage')
      damage: {shank_scale: {leg: 3, factor: 0.35}}
    model: cnn
    episodes: 20             # per condition (calibration, intact, damaged, adapted), same seeds
    steps: 56
    detect_window: 8        # one gait period (8 control steps)
    statistic: cusum        # CUSUM of the squared standardised error: catches a bias and a wider spread
    calibration_quantile: 1.0
    threshold_margin: 1.5
    regait_generations: 6   # re-optimise the gait on the damaged robot before collecting its new data
    regait_fitness: odometry  # the gait objective on the robot's own odometry (privileged: the upper bound)
    adapt_episodes: 20
    heldout_episodes: 4
    labels: odometry
    finetune: full
    finetune_seconds: 120
