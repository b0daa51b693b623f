# A small set like robust_default, for tests (test_certify, test_safe_tuning).
name: small_robust
base:
  preset: realistic
  overrides:
    controller.delay_compensation: reference_time
sample:
  size: 2
  seed: 0
  paths:
  - circle
  - sine
  ranges:
    masses:
      keys:
      - robot.mc
      - robot.mw
      - robot.m
      - robot.Im
      - robot.Iw
      - robot.Ic
      scale:
      - 0.9
      - 1.1
    robot.R:
      scale:
      - 0.97
      - 1.03
    initial_offset.y:
      range:
      - -0.03
      - 0.03
holdout:
  size: 3
  seed: 7
