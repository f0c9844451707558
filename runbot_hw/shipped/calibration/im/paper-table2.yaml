# Forward internal model of the seed paper, Table 2 (appendix); runbot-robot.md §0.12.
# Neurons 1-12 are the inputs below, 13 the input bias, 14-16 hidden (tanh), 17 the hidden
# bias, 18 the output. The paper does not say which input index carries which signal: the
# order below (the 8 motor neurons joint by joint, extensor first, then the 4 angles) is our
# reading of Fig. 3 and is unconfirmed. The text gives g(x) = tanh(x), so steepness 1.
name: paper-table2
source: Schröder-Schetelig, Manoonpong, Wörgötter 2010, Autonomous Robots, Table 2
inputs: [em_lhip, fm_lhip, em_lknee, fm_lknee, em_rhip, fm_rhip, em_rknee, fm_rknee,
         lhip, lknee, rhip, rknee]
steepness_hidden: 1.0
steepness_output: 1.0
angle_range_deg:   # joint servo ranges mapped to [-1, 1]
  lhip: [54.0, 126.0]
  rhip: [54.0, 126.0]
  lknee: [90.0, 180.0]
  rknee: [90.0, 180.0]
hidden:  # rows 14, 15, 16; columns 1..12 then 13 (bias)
  - [-0.454, -4.000, 0.136, 0.463, -0.139, 0.102, 0.204, 0.401, 0.058, -0.685, 1.050, -2.177, 1.276]
  - [-1.732, 4.235, -0.995, -0.110, 0.402, 0.134, -0.017, -0.640, -2.831, 0.528, 1.143, 3.361, -3.887]
  - [0.253, -2.581, -0.830, -0.211, -5.286, -0.136, -4.282, 1.618, 2.454, -2.766, 1.598, -0.250, 1.619]
output: [0.390, 0.363, 0.347, 0.245]  # from 14, 15, 16, then 17 (bias)
