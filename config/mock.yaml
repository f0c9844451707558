# runbot run against the mock board (no physics). Paths are relative to this file.
rate_hz: 250            # control ticks per second (up to 1000)
board: mock://          # board URL: mock://, sim://?track=1&seed=3, usbdux://, serial:///dev/ttyACM0
calibration: ../calibration/mock.yaml
im: ../calibration/im/paper-table2.yaml
gait_file: ../calibration/gaits.yaml
gait: default
w: 0.05                 # UBC control weight of eq. (2)
log_dir: ../logs        # MCAP logs, one per run, named by start time
