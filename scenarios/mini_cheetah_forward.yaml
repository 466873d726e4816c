# forward on grass with the mini_cheetah preset (docs/world.md, "Real quadrupeds"); needs the robots extra.
# The gait stage climbs the forward gait on this robot from the cpg trot.
extends: robot_base.yaml
name: mini_cheetah_forward
description: "MPC forward task on grass with the mini_cheetah robot (URDF from pybullet_data)"
simulator:
  plugin: mini_cheetah
tasks:
  - plugin: forward
stages:
  control:
    terrain: grass
