# forward on grass with the laikago preset (docs/world.md, "Real quadrupeds"); needs the robots extra.
# The gait stage climbs the forward gait on this robot from the cpg trot.
extends: robot_base.yaml
name: laikago_forward
description: "MPC forward task on grass with the laikago robot (URDF from pybullet_data)"
simulator:
  plugin: laikago
tasks:
  - plugin: forward
stages:
  control:
    terrain: grass
