# turn_right on grids: shares gait, data and models with every terrain × task scenario
# (they all extend base.yaml and differ only in the control stage), so after the first
# one only the control stage runs anew.
extends: base.yaml
name: turn_right_grids
description: "MPC turn_right task on the grids terrain; self-models trained on all four textures"
tasks:
  - plugin: turn_right
stages:
  control:
    terrain: grids
