# backward on color_dots: shares gait, data and models with every terrain × task scenario
# (they all extend base.yaml and differ only in the control stage), so after the first
# one only the control stage runs anew.
extends: base.yaml
name: backward_color_dots
description: "MPC backward task on the color_dots terrain; self-models trained on all four textures"
tasks:
  - plugin: backward
stages:
  control:
    terrain: color_dots
