# turn_right on grass: shares gait, data and models with every terrain × task scenario
# (they all extend base.yaml and differ only in the control stage), so after the first
# one only the control stage runs anew.
extends: base.yaml
name: turn_right_grass
description: "MPC turn_right task on the grass terrain; self-models trained on all four textures"
tasks:
  - plugin: turn_right
stages:
  control:
    terrain: grass
