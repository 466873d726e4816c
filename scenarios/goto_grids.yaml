# goto on grids: walk to a goal 1.5 m away — straight ahead, 30° to the left, 30° to the right —
# steering by its own odometry: the position integrated from the self-model's predicted steps, the
# heading from the robot's rate gyro (stages.control.heading).
# Each goal gets its own gait (hill-climbed on its reward over 40 steps, half the episode: the robot
# stops once its own odometry says it has arrived, so the gait should get there early), the data
# mix the three gaits, and the 4 goto_<terrain> scenarios share gait, data and models (they
# differ only in the control stage), so after the first one only the control stage runs anew.
extends: base.yaml
name: goto_grids
description: "MPC goto task (goals 1.5 m at 0°, +30°, −30°) on the grids terrain; self-models trained on all four textures"
tasks:
  - {plugin: goto, distance: 1.5, bearing: 0, label: goto_ahead}
  - {plugin: goto, distance: 1.5, bearing: 30, label: goto_left30}
  - {plugin: goto, distance: 1.5, bearing: -30, label: goto_right30}
stages:
  gait: {rollout_steps: 40}   # the goto objective telescopes to the distance gained by the rollout's end: the gait that gains most in 10 s
  control:
    terrain: grids
    steps: 80                 # 20 s
    plan_gaits: all           # MPC plans around all three goal gaits and steers by switching: chosen on tuning seeds (docs/tasks.md)
    goal_heading: 4           # each candidate's turn toward the goal counts besides its progress: chosen on tuning seeds (docs/tasks.md)
    heading: gyro             # the heading estimate from the IMU's gyro, not the model's predicted turns: chosen on tuning seeds (docs/tasks.md)
