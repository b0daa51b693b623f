# The default parameter file of launch/graph.launch.py: it sets nothing, so each node keeps
# its defaults (or what --ros-args give it). Pass params_file:=runs/<run>/gains.yaml for tuned
# gains.
/**:
  ros__parameters: {}
