# The controller node driving a ros2_control robot (see ros/robot_output.py), e.g.
#   ros2 run diffdrive_pid controller --gains-file runs/<run>/gains.yaml \
#     --ros-args --params-file config/robot_controller.yaml
# The robot's own odometry (or a localisation output), the reference sampled by the
# controller at the odometry's time, the efforts to an effort_controllers/
# JointGroupEffortController whose joints are listed in this order, and the watchdog.
/**:
  ros__parameters:
    input:
      odom_topic: /odom
      reference: internal
    output:
      topic: /effort_controller/commands
      joint_order: [left_wheel_joint, right_wheel_joint]
    watchdog:
      odom_timeout: 0.2
      max_position_error: 0.3
