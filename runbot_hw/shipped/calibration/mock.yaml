# Calibration of the mock board's crude kinematic robot (firmware_io/mock.py):
# its pots read angle/45 V, feet 0.2 V on the ground and 4.0 V lifted, accel 0.5 V at rest.
version: 1
robot: mock
board: mock
notes: inverse of the mock board's hidden sensor model; written by hand
joints:
  lhip:  {offset_deg: 0.0, gain_deg_per_v: 45.0, min_deg: 54.0, max_deg: 126.0}
  lknee: {offset_deg: 0.0, gain_deg_per_v: 45.0, min_deg: 90.0, max_deg: 180.0}
  rhip:  {offset_deg: 0.0, gain_deg_per_v: 45.0, min_deg: 54.0, max_deg: 126.0}
  rknee: {offset_deg: 0.0, gain_deg_per_v: 45.0, min_deg: 90.0, max_deg: 180.0}
feet:
  lfoot: {threshold_v: 2.0, contact_below: true}
  rfoot: {threshold_v: 2.0, contact_below: true}
accel: {zero_v: 0.5, scale: 1.0}
motors:
  lhip:  {sign: 1, limit_v: 4.8}
  lknee: {sign: 1, limit_v: 4.8}
  rhip:  {sign: 1, limit_v: 4.8}
  rknee: {sign: 1, limit_v: 4.8}
ubc: {min_deg: 19.0, max_deg: 157.4, pulse_us_at_min: 600.0, pulse_us_at_max: 2400.0}
