# The paper's eq 11 taken literally: e_d = sqrt(e_x^2 + e_y^2) cannot brake.
# Merged over default.yaml.
controller:
  distance_error: unsigned
