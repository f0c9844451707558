# Forward internal model trained by runbot train-im (batch, both)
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
- - 1.4663132874792697
  - -4.901596773854075
  - 13.426189764143324
  - -55.89563913202409
  - -5.049857432836616
  - 40.26379364414927
  - 2570.9661282331354
  - -5.102925013565266
  - -0.7493679477818107
  - 0.7004244714122108
  - 0.5334408537161505
  - -18.777913863709966
  - 0.5970698552231786
- - -4.989212239866872
  - 109.90982765561913
  - 1179.5773108785006
  - -2.056613470494573
  - 225.21174229964723
  - -4.808567187257594
  - -0.623108603980393
  - 0.9057338685176846
  - 6.182131426211823
  - -9.889322554841588
  - 5.017276989917174
  - -0.020892290780695624
  - 2.3101054400093535
- - 201.14407658036743
  - -2.0138180965768657
  - 0.35590080865910356
  - 3.4286603286770574
  - -2.1955136409050775
  - 215.8633476707458
  - 288.42015734341226
  - -2.194191976520152
  - -9.639165571027556
  - 0.4585018832138048
  - -1.2958331030335417
  - -0.10727508192997419
  - 0.8493926941747393
output:
- 0.09064913034120835
- 0.35839089772781646
- 0.350961890061102
- 0.2000667641377023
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
  method: batch
  epochs: 1500
  train_mse: 0.019876656701551008
  test_mse: 0.01958674824343182
  restart: 0
