# runbot run against the mock board (no physics). Bare names are files shipped with runbot_hw.
rate_hz: 250            # control ticks per second (up to 1000)
board: mock://          # board URL: mock://, sim://?track=1&seed=3, usbdux://, serial:///dev/ttyACM0
calibration: mock
im: paper-table2
gait_file: gaits
gait: default
w: 0.05                 # UBC control weight of eq. (2)
