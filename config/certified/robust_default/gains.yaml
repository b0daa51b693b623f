# Best gains of a diffdrive_pid tuner run; load with
#   --ros-args --params-file gains.yaml
/**:
  ros__parameters:
    velocity:
      kp: 7.623336505893581
      ki: 4.66399752861725
      kd: 0.96590906874488
    azimuth:
      kp: 1.741856701105878
      ki: 7.93163990830318
      kd: 0.18171399760411008
    distance_error: along
    torque_limit: 0.25
    antiwindup_strategy: back_calculation
    tracking_time_constant: 0.0
    derivative_filter_time_constant: 0.02
    lateral_gain: 0.24693354491378128
    delay_compensation: reference_time
