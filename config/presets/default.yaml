# The default scenario (docs/model.md): Table 1 of the paper, along-track distance error, no
# limits, no noise, no delay: the paper's idealised loop.
robot:
  R: 0.05          # wheel radius [m]
  L: 0.1           # half the wheel separation [m] (the paper's 2L is the track width)
  d: 0.1           # centre of mass ahead of the axle [m]
  mc: 1.8          # chassis mass [kg]
  mw: 0.1          # wheel mass [kg]
  m: 2.0           # total mass [kg]
  Im: 0.0025       # wheel inertia about a diameter [kg m^2]
  Iw: 0.001        # wheel inertia about its axle [kg m^2]
  Ic: 0.0          # chassis yaw inertia about C [kg m^2] (not in the paper)
  k: 1.0           # torque gain (not in the paper)
  c: 0.0           # viscous wheel friction [N m s] (not in the paper)
  centripetal: true
  tau_max: 0.0     # motor torque limit per wheel [N m], applied by the plant; 0 = none
trajectory:
  shape: circle    # circle | sine (eqs 15, 16) | lemniscate | square | waypoints | path
  t_end: 5.0       # [s]; 0 for lemniscate, square, waypoints, path: the time its profile needs
  v: 1.0           # circle speed; the speed (top speed) along the other paths [m/s]
  scale: 1.0       # circle: turns in t_end; lemniscate: half-width [m]; square: side [m]
  corner_radius: 0.25  # square: its corners' radius [m] (> 0, at most scale / 2)
  file: ''         # waypoints: a YAML list or CSV of x, y [, t] (odom frame, m and s);
                   # path: an MCAP recording with a nav_msgs/Path (frame odom) on topic
  topic: /plan     # path: the recording's topic (its last message)
  profile: constant  # lemniscate, square, waypoints, path: constant | trapezoidal | stamps
  a_max: 0.5       # trapezoidal: acceleration and braking [m/s^2]
  a_lat_max: 5.0   # the largest v^2 |curvature| a profile may ask [m/s^2]
sampling:
  dt: 0.01         # sample period [s]
  substeps: 1      # control and RK4 steps per sample
controller:
  distance_error: along               # along | signed | unsigned
  torque_limit: null                  # the controller's own clamp [N m]; null = robot.tau_max, 0 = none
  antiwindup_strategy: none           # none | conditional_integration | back_calculation
  tracking_time_constant: 0.0         # back-calculation Tt [s]; 0 = sqrt(kd/ki), or kp/ki
  derivative_filter_time_constant: 0.0  # Tf [s] of kd s / (Tf s + 1); 0 = unfiltered
  lateral_gain: 0.0                   # k_lat [1/m]: track theta_d + atan(k_lat n); 0 = the paper's theta_d
  delay_compensation: none            # none | reference_time (a delayed pose meets its own reference)
sensing:
  pose_noise_stddev: 0.0   # Gaussian noise on the x and y the controller sees [m]
  yaw_noise_stddev: 0.0    # on the yaw it sees [rad]
  delay_samples: 0         # the controller sees the pose of this many samples ago
  seed: 0                  # one noise sequence per seed, the same for every candidate
cost:
  effort_weight: 0.0       # J = MSE + effort_weight mean(tau_R^2 + tau_L^2)
  smoothness_weight: 0.0   #       + smoothness_weight mean(dtau_R^2 + dtau_L^2)
  settle_time: 1.0         # the outcome (tracked | lost | limit_cycle | diverged) judges t >= this [s]
  lost_distance: 0.2       # lost: the position error passes this after settle_time [m]
  max_saturated_fraction: 0.5  # limit_cycle: more of the control steps after it at the torque limit
initial_state: matched     # matched | v1 | rest
initial_offset: {x: 0.0, y: 0.0, theta: 0.0}   # added to the start pose [m, m, rad]
plant:                     # the MuJoCo plant, used with --plant mujoco (docs/mujoco.md)
  mjcf: ''                 # your own MJCF file; '' = generated from robot.*
  timestep: 0.001          # MuJoCo's timestep [s]; must divide the control step dt / substeps
  right_actuator: right_motor   # the wheel motors and the chassis body (base_link, free joint)
  left_actuator: left_motor     # of the MJCF
  chassis_body: chassis
  contact: stiff           # generated MJCF: stiff (rolls like the model) | default (MuJoCo's soft)
