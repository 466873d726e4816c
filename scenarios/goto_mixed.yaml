# goto on the mixed terrain of forward_mixed.yaml (a ground of patches whose look carries its
# friction; docs/terrain.md): walk to a goal 1.5 m away at 0° and ±30°, steering with the
# self-model's own odometry, where a model that knows the ground underfoot drifts less.
extends: forward_mixed.yaml
name: goto_mixed
description: "MPC goto task (goals 1.5 m at 0°, +30°, −30°) on a ground of patches whose appearance carries its friction"
tasks:
  - {plugin: goto, distance: 1.5, bearing: 0, label: goto_ahead}
  - {plugin: goto, distance: 1.5, bearing: 30, label: goto_left30}
  - {plugin: goto, distance: 1.5, bearing: -30, label: goto_right30}
stages:
  gait: {rollout_steps: 40}   # as goto_grass.yaml
  control:
    steps: 80
