# turn_right on color_dots: shares gait, data and models with every terrain × task scenario
# (they all extend base.yaml and differ only in the control stage), so after the first
# one only the control stage runs anew.
extends: base.yaml
name: turn_right_color_dots
description: "MPC turn_right task on the color_dots terrain; self-models trained on all four textures"
tasks:
  - plugin: turn_right
stages:
  control:
    terrain: color_dots
