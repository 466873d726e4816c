# turn_right on color_dots: shares gait, data and models with the other turn_right_<terrain>
# scenarios (they extend base.yaml and differ only in the control stage's terrain), so after the
# first one only the control stage runs anew. The gait is the turn_right task's own (stages.gait).
extends: base.yaml
name: turn_right_color_dots
description: "MPC turn_right task on the color_dots terrain; self-models trained on all four textures"
tasks:
  - plugin: turn_right
stages:
  control:
    terrain: color_dots
