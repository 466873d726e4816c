# forward on mixed terrain: a ground of patches (docs/textures.md, "Patch terrains") whose look
# carries its friction: each Voronoi patch (0.3-1.5 m) shows one of the four texture families and
# grips like that family's material (rug 0.9, grass 0.45, grids 0.25, color_dots 0.12). Data,
# models and control all on this ground; what differs from base.yaml, and why:
# - textures: only `patches` (its texture seeds are different layouts);
# - no `friction` randomizer: the friction under each foot comes from the patch it stands on,
#   so that what the camera sees can tell the model how the ground will respond;
# - texture_crop limited to [0.5, 1]: a crop of 0.1 magnifies the tile tenfold and the robot
#   would rarely cross a patch boundary within an episode;
# - 200 collection episodes (half the main job's), so that this main job, with its two more
#   models and the visual models' memory frames, stays near the main job's time.
extends: base.yaml
name: forward_mixed
description: "MPC forward task on a ground of patches whose appearance carries its friction"

textures:
  - plugin: patches

randomizers:
  - plugin: texture_crop
    low: 0.5
  - plugin: texture_rotation
  - plugin: texture_translation
  - plugin: brightness
  - plugin: blur
  - plugin: torque_limit
  - plugin: position_noise

models:            # base.yaml's four, the visual ones with a memory of earlier frames (the ground the
                   # feet stand on now entered the view 6-27 steps earlier at 0.1 m/s), and the
                   # privileged friction oracles (offline bounds: never controllers)
  cnn: {memory: [6, 12, 20]}
  cnn_imu: {memory: [6, 12, 20]}
  friction_oracle: {plugin: friction_oracle}
  friction_oracle_imu: {plugin: friction_oracle_imu}

tasks:
  - plugin: forward

stages:
  collect: {episodes: 200}
  control:
    terrain: patches
    controllers: [open_loop, mpc+action_only, mpc+imu_ekf, mpc+cnn, mpc+cnn_imu]
