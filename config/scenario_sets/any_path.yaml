# Robust tuning across paths: train on the paper's circle and sine and a lemniscate; hold
# out a square with rounded corners (trapezoidal speed) and three seeded random waypoint splines
# (config/paths/random_*.yaml, core.paths.random_waypoints). The perturbations are
# robust_default's: masses and inertias +-20 %, wheel radius +-5 %, start offsets, noise seeds.
# Schema: diffdrive_pid/core/scenario_set.py. 4 points x 3 paths = 12 training scenarios,
# 8 points x 4 paths = 32 held-out ones.
name: any_path
base:
  preset: realistic
  overrides: {controller.delay_compensation: reference_time}
sample:
  size: 4
  seed: 0
  paths:
    - circle
    - sine
    - {name: lemniscate, shape: lemniscate, scale: 1.5}
  ranges:
    masses:
      keys: [robot.mc, robot.mw, robot.m, robot.Im, robot.Iw, robot.Ic]
      scale: [0.8, 1.2]
    robot.R: {scale: [0.95, 1.05]}
    initial_offset.x: {range: [-0.05, 0.05]}
    initial_offset.y: {range: [-0.05, 0.05]}
    initial_offset.theta: {range: [-0.1, 0.1]}
    sensing.seed: {integers: [0, 1000000]}
holdout:
  size: 8
  seed: 1
  paths:
    # at a constant 1 m/s its corners ask a yaw-rate step the 0.25 N m motors cannot give
    # (7 of 8 held-out episodes rode the limit: limit_cycle); slow into them instead
    - {name: square, shape: square, scale: 1.5, corner_radius: 0.3, profile: trapezoidal,
       a_lat_max: 1.5}
    - {name: random_1, shape: waypoints, file: ../paths/random_1.yaml}
    - {name: random_2, shape: waypoints, file: ../paths/random_2.yaml}
    - {name: random_3, shape: waypoints, file: ../paths/random_3.yaml}
bounds: {lower: 0.0, upper: 10.0, lateral_gain: [0.0, 20.0]}
constraints:
  min_phase_margin: 30.0
  min_delay_margin: 0.01
