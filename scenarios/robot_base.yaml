# The shared base of the real-robot scenarios (a1_forward, laikago_forward, mini_cheetah_forward):
# base.yaml's pipeline on a URDF quadruped from pybullet_data (pip install -e ".[robots]").
# What differs from base.yaml, and why:
# - the torque randomization is relative to the robot's own motors (torque_scale, Table 1's
#   1.5-2 N·m range as a fraction of 1.8 N·m), since an absolute 1.5-2 N·m would leave a
#   12-25 kg robot on the ground;
# - a smaller dataset and study than the main job (200 episodes), so that a robot runs end to
#   end in about half the main job's time; the control stage keeps its 20 episodes.
extends: base.yaml
name: robot_base
description: "A URDF quadruped (set simulator.plugin) on base.yaml's pipeline, with relative torque randomization"

simulator:
  plugin: a1

randomizers:
  - plugin: texture_crop
  - plugin: texture_rotation
  - plugin: texture_translation
  - plugin: brightness
  - plugin: blur
  - plugin: torque_scale
  - plugin: position_noise
  - plugin: friction

stages:
  collect: {episodes: 200}
