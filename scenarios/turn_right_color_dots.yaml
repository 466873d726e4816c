# turn_right on color_dots: shares gait, data and models with the other turn_right_<terrain>
# scenarios (they extend base.yaml and differ only in the control stage's terrain), so after the
# first one only the control stage runs anew.
# The gait is the mirror image of the turn_left gait: the gait stage's climb of turn_right itself
# found a weak one (-1.24 rad in 14 s without noise against turn_left's +3.03), and the dart robot
# is left-right symmetric, so the mirror of the turn_left gait turns right by the same angle
# (docs/tasks.md). The parameters are the turn_left gait that scenarios/turn_left_<terrain>.yaml
# climb (seed 0), written here by: experiments/mirror_gait.py <run>/gait/gait.json --task turn_right
extends: base.yaml
name: turn_right_color_dots
description: "MPC turn_right task on the color_dots terrain (the turn_left gait mirrored); self-models trained on all four textures"
gait: {plugin: cpg, mirror: true}
tasks:
  - plugin: turn_right
stages:
  gait:
    gaits:
      turn_right: {params: [-0.4865927668310962, 0.16212149680463517, 0.1496688754325135, 0.9359633259185608, 0.43968795444007924, 0.7343756079605197, 0.9359284751546547, 4.8644858976854, 3.3133353614661085, 0.3752668136424516]}
  control:
    terrain: color_dots
    tilt_cost: 2   # as turn_left, its mirror: no cost tried kept every controller under 10 % falls on turn_right's own tuning seeds (docs/tasks.md)
