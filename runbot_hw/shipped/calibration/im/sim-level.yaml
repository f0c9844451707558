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
- - 0.348009807783859
  - 0.45235511681078955
  - -0.1268536230675525
  - 0.3373793527013764
  - 0.3689985194650285
  - 0.4547573184403564
  - -0.2053164407285496
  - 0.3289821101193533
  - -0.06656318667237722
  - 0.625986121076065
  - 0.0544060103718809
  - 0.6657760580485925
  - -0.025297829061138744
- - 0.04124461131256006
  - 0.06991595755531159
  - -0.010920302060457382
  - 0.036945339738968234
  - 0.015053933568897926
  - 0.022948968056102397
  - -0.003126233404335809
  - 0.01602198133668981
  - 0.03549648747825877
  - -0.11188099399751898
  - 0.03586535478318409
  - -0.10966335502802513
  - 0.052336592270430526
- - 0.5276501461312691
  - 0.4538444709313364
  - -0.2195441606035045
  - 0.5643807666308556
  - 0.48572935407216905
  - 0.42005879121852463
  - -0.2590084329847941
  - 0.5437793395640661
  - 0.15654535563941427
  - -0.250571445626873
  - 0.1876494408432487
  - -0.22033945610403102
  - 0.9464316341075002
output:
- 0.7988073322565251
- 0.15678868526383705
- -0.85363195364275
- 0.057568293540159715
source: runbot train-im
training:
  logs:
  - logs/experiments/walks/sim-tracklevel-seed0-20261218T111309.445540Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed1-20261218T111309.654729Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed2-20261218T111312.356671Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed3-20261218T111312.425583Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed4-20261218T111315.260285Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed5-20261218T111315.486208Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed6-20261218T111318.131225Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed7-20261218T111318.971290Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed8-20261218T111321.399030Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed9-20261218T111322.433828Z.mcap
  method: incremental
  epochs: 60
  train_mse: 0.0025372901681442886
  test_mse: 0.002583257231963123
  restart: 1
  output_bias_centred_by: 0.0017152089844937146
