# Robust tuning over the realistic preset (sensor noise, delay, torque limit): masses and
# inertias +-20 % (one draw for all, so m = mc + 2 mw holds), wheel radius +-5 %, start
# offsets up to 5 cm in x and y and 0.1 rad in theta, and a noise seed per point.
# Schema: diffdrive_pid/core/scenario_set.py. sample.size and holdout.size count Latin
# hypercube points; each point runs on both paths: 8 x 2 = 16 training scenarios and
# 32 x 2 = 64 held-out ones, drawn from the same ranges with their own seed.
name: robust_default
base:
  preset: realistic
  # A delayed pose meets the reference of its own time (MODEL.md, "Converging to the path"):
  # the sensing delay of realistic then leaves no bias that no gain removes.
  overrides: {controller.delay_compensation: reference_time}
sample:
  size: 8
  seed: 0
  paths: [circle, sine]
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
  size: 32
  seed: 1
# The problem this set poses: the gains that hold here are small (with yaw noise, one sample of
# delay and a 0.25 N m limit, kp2 above ~10 rides the limit), so the search box is [0, 10], and
# both linearised loops must keep 30 deg of phase and one more sample (0.01 s) of delay. The
# lateral gain k_lat (1/m) is searched too, in its own box: it steers back onto the path.
bounds: {lower: 0.0, upper: 10.0, lateral_gain: [0.0, 20.0]}
constraints:
  min_phase_margin: 30.0
  min_delay_margin: 0.01
