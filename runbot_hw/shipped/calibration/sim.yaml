# Calibration of the simulated RunBot's default robot (sim://?robot=0), the exact inverse of
# its hidden sensor model (firmware_io/sim/hidden.py, calibration_data). The right-side pots
# and motors are mounted mirrored, hence the negative gains and signs.
version: 1
robot: sim
created: "2026-12-14"
notes: written from HiddenRobot.draw(0); runbot calibrate --auto will replace this procedure
board: sim
joints:
  lhip:
    offset_deg: 93.247967
    gain_deg_per_v: 49.648578
    min_deg: 54.0
    max_deg: 126.0
  lknee:
    offset_deg: 143.997302
    gain_deg_per_v: 50.678281
    min_deg: 90.0
    max_deg: 180.0
  rhip:
    offset_deg: 103.081928
    gain_deg_per_v: -49.39858
    min_deg: 54.0
    max_deg: 126.0
  rknee:
    offset_deg: 130.720973
    gain_deg_per_v: -49.775902
    min_deg: 90.0
    max_deg: 180.0
feet:
  lfoot:
    threshold_v: 1.6922
    contact_below: true
  rfoot:
    threshold_v: 1.6287
    contact_below: true
accel:
  zero_v: 1.606051
  scale: 3.203104
motors:
  lhip:
    sign: 1
    limit_v: 4.0
  lknee:
    sign: 1
    limit_v: 4.0
  rhip:
    sign: -1
    limit_v: 4.0
  rknee:
    sign: -1
    limit_v: 4.0
ubc:
  min_deg: 19.0
  max_deg: 157.4
  pulse_us_at_min: 568.656
  pulse_us_at_max: 2433.003

