# turn_left on grass: shares gait, data and models with every terrain × task scenario
# (they all extend base.yaml and differ only in the control stage), so after the first
# one only the control stage runs anew.
extends: base.yaml
name: turn_left_grass
description: "MPC turn_left task on the grass terrain; self-models trained on all four textures"
tasks:
  - plugin: turn_left
stages:
  control:
    terrain: grass
