# turn_left on rug: shares gait, data and models with the other turn_left_<terrain>
# scenarios (they extend base.yaml and differ only in the control stage's terrain), so after the
# first one only the control stage runs anew. The gait is the turn_left task's own (stages.gait).
extends: base.yaml
name: turn_left_rug
description: "MPC turn_left task on the rug terrain; self-models trained on all four textures"
tasks:
  - plugin: turn_left
stages:
  control:
    terrain: rug
    tilt_cost: 2   # the planner's cost on tipping the torso, chosen on tuning seeds (docs/tasks.md, "Turns that stay up")
