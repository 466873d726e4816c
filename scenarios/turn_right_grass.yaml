# turn_right on grass: shares gait, data and models with the other turn_right_<terrain>
# scenarios (they extend base.yaml and differ only in the control stage's terrain), so after the
# first one only the control stage runs anew. The gait is the turn_right task's own (stages.gait).
extends: base.yaml
name: turn_right_grass
description: "MPC turn_right task on the grass terrain; self-models trained on all four textures"
tasks:
  - plugin: turn_right
stages:
  control:
    terrain: grass
