# The default scenario (docs/model.md): Table 1 of the paper, signed distance error.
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
trajectory:
  shape: circle    # circle | sine
  t_end: 5.0       # [s]
  v: 1.0           # circle speed [m/s]
  scale: 1.0       # circle: turns in t_end
sampling:
  dt: 0.01         # sample period [s]
  substeps: 1      # control and RK4 steps per sample
controller:
  distance_error: signed   # signed | unsigned | along
initial_state: matched     # matched | v1 | rest
