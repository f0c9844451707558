# Forward internal model trained by runbot train-im (incremental, both)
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
- - -0.9434988261524029
  - -0.06180250710294878
  - 0.19847591647532878
  - -1.0847824771856118
  - -0.08967579548097133
  - -0.914804769953547
  - -0.0654121723724827
  - -0.16097323569787272
  - -0.8057194700156581
  - 0.10178968040889935
  - 1.5860104515234326
  - -1.266882731958705
  - 0.09541508855070184
- - -0.19615682085603328
  - -0.9666208894802649
  - 0.07707467077973987
  - -0.3028449323321194
  - -1.0399352394515873
  - -0.07243022701394716
  - 0.2180561230212914
  - -1.2109111783933684
  - 1.5973505790651723
  - -1.3375864441055412
  - -0.8450575449265609
  - 0.2310209525392446
  - 0.19923618864928833
- - 0.20294443236681436
  - 0.17454704243384536
  - -0.09936228002323268
  - 0.15682892879127916
  - 0.17804668524339087
  - 0.1315228863978182
  - -0.04429615961409495
  - 0.19294559510818324
  - -0.15098423000976288
  - 0.302100591971937
  - -0.07803903723099849
  - 0.34078153738534805
  - -0.5173082595774654
output:
- 0.8515923859051416
- 0.8439396474642885
- 0.9577618012684709
- 1.2779669296215386
source: runbot train-im
training:
  logs:
  - logs/experiments/walks/sim-tracklevel-seed0-20261214T074437.579762Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed1-20261214T074437.573298Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed2-20261214T074439.924974Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed3-20261214T074440.301469Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed4-20261214T074442.084753Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed5-20261214T074442.789939Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed6-20261214T074444.196518Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed7-20261214T074444.834559Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed8-20261214T074446.229592Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed9-20261214T074447.132818Z.mcap
  method: incremental
  epochs: 60
  train_mse: 0.019735266197304882
  test_mse: 0.02050219453221936
  restart: 0
  output_bias_centred_by: -0.017539815499994296
