# The default config: runbot run / runbot sim against the simulated RunBot.
# A bare name (sim, sim-level, gaits) is a file shipped with runbot_hw; a path (./x.yaml,
# ../calibration/robot.yaml, /etc/runbot/robot.yaml) is relative to this file's folder.
rate_hz: 250
board: sim://?track=level
calibration: sim        # the simulated robot's; `runbot calibrate` makes one for a real robot
im: sim-level           # trained on the simulated robot; paper-table2 is the paper's (Table 2)
gait_file: gaits
gait: default
w: 0.0
# ubc_start_deg: 54.5    # the UBC's angle at the start (default its zero); with w: 0 it stays
# log_dir: /var/log/runbot   # default: ./logs in the working folder (the unit passes --log-dir)
log_rotate_mb: 512      # the log continues in a new file past this size...
log_rotate_min: 60      # ...or this age
stall_ticks: 25         # a tick this many periods late is a stall: a fault (docs/safety.md)
# control_group: runbot  # its members may send every command on the control socket (beside
#                        # the daemon's user and root); anyone else who can reach it: status
#                        # and estop only (docs/safety.md)
# im_learning:           # online IM learning (runbot run|sim --learn-im), beyond the paper
#   enabled: false
#   rate: 0.002           # slow enough to leave a slope's error to the body controller
#   gate_n: 0.05          # learn only while |N_UBC - 1| <= gate_n; null: on every tick
