# forward on grass with the a1 preset (docs/world.md, "Real quadrupeds"); needs the robots extra.
# The gait stage climbs the forward gait on this robot from the cpg trot.
extends: robot_base.yaml
name: a1_forward
description: "MPC forward task on grass with the a1 robot (URDF from pybullet_data)"
simulator:
  plugin: a1
tasks:
  - plugin: forward
stages:
  control:
    terrain: grass
