"""The ``dart`` simulator plugin: dartpy physics, a parametric 12-DOF quadruped (or any
URDF robot), the egocentric ground camera and a torso IMU. See docs/world.md."""
