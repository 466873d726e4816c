# backward on grass: shares gait, data and models with the other backward_<terrain>
# scenarios (they extend base.yaml and differ only in the control stage's terrain), so after the
# first one only the control stage runs anew. The gait is the backward task's own (stages.gait).
extends: base.yaml
name: backward_grass
description: "MPC backward task on the grass terrain; self-models trained on all four textures"
tasks:
  - plugin: backward
stages:
  control:
    terrain: grass
