# The controller node's default parameters (a ROS parameter file, like a tuner's gains.yaml):
#   ros2 run diffdrive_pid controller --ros-args --params-file config/controller.yaml
# Modest stable gains for the default scenario (circle MSE 3.9e-05: `evaluate --gains 50 1 0.5
# 30 0 0.5`); tune better ones with `tuner`. Loop 1 (velocity) acts on e_d, loop 2 (azimuth)
# on e_theta.
/**:  # the controller node wherever it runs (a namespace, a new name); other nodes ignore it
  ros__parameters:
    velocity: {kp: 50.0, ki: 1.0, kd: 0.5}
    azimuth: {kp: 30.0, ki: 0.0, kd: 0.5}
    distance_error: along
