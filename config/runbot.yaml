# The default config: runbot run / runbot sim against the simulated RunBot.
# Paths are relative to this file.
rate_hz: 250
board: sim://?track=level
calibration: ../calibration/sim.yaml
im: ../calibration/im/sim-level.yaml   # trained on the simulated robot; paper-table2.yaml is the real one
gait_file: ../calibration/gaits.yaml
gait: default
w: 0.0
log_dir: ../logs
log_rotate_mb: 512      # the log continues in a new file past this size...
log_rotate_min: 60      # ...or this age
