# forward on grass: shares gait, data and models with the other forward_<terrain>
# scenarios (they extend base.yaml and differ only in the control stage's terrain), so after the
# first one only the control stage runs anew. The gait is the forward task's own (stages.gait).
extends: base.yaml
name: forward_grass
description: "MPC forward task on the grass terrain; self-models trained on all four textures"
tasks:
  - plugin: forward
stages:
  control:
    terrain: grass
