# Forward internal model trained by runbot train-im (incremental, both, 12-3-1)
name: sim-level
inputs:
- em_lhip
- fm_lhip
- em_lknee
- fm_lknee
- em_rhip
- fm_rhip
- em_rknee
- fm_rknee
- lhip
- lknee
- rhip
- rknee
steepness_hidden: 1.0
steepness_output: 1.0
angle_range_deg:
  lhip:
  - 54.0
  - 126.0
  rhip:
  - 54.0
  - 126.0
  lknee:
  - 90.0
  - 180.0
  rknee:
  - 90.0
  - 180.0
hidden:
- - 0.3333837550689162
  - 0.45728313105662255
  - -0.1159638874697643
  - 0.3233547057211751
  - 0.3541910412687261
  - 0.45796483991579046
  - -0.191797549242504
  - 0.3105558853996833
  - -0.05913305495939002
  - 0.6125698739529329
  - 0.04077391805644655
  - 0.6437493463782438
  - -0.010684480741173017
- - 0.04427602030556107
  - 0.0789338200601242
  - -0.004355766347661191
  - 0.03920409114379599
  - 0.022350761904258304
  - 0.03016662509977584
  - 0.008942373253971621
  - 0.02108677106419272
  - 0.03843454013169676
  - -0.13082211356428086
  - 0.038381662078154466
  - -0.13344076323407542
  - 0.052752406063232005
- - 0.539831683375911
  - 0.46014322960655457
  - -0.19964240080341158
  - 0.577864602637025
  - 0.5117590505144161
  - 0.41518682402512397
  - -0.24228685409296463
  - 0.5752431679807999
  - 0.1675638547920793
  - -0.26759174199620933
  - 0.1931443271030915
  - -0.23821232512812962
  - 0.9610124299010995
output:
- 0.7990468327569383
- 0.1941977330131937
- -0.8642118568071133
- 0.07208227043279722
source: runbot train-im
training:
  logs:
  - logs/experiments/walks/sim-tracklevel-seed0-20261218T152510.419584Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed1-20261218T152510.405115Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed2-20261218T152512.932660Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed3-20261218T152512.968208Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed4-20261218T152515.303954Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed5-20261218T152515.603186Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed6-20261218T152517.848533Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed7-20261218T152518.175252Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed8-20261218T152520.445598Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed9-20261218T152520.648621Z.mcap
  method: incremental
  epochs: 60
  train_mse: 0.0025615210612641077
  test_mse: 0.002513851182755283
  restart: 1
  output_bias_centred_by: -0.011535736377995388
