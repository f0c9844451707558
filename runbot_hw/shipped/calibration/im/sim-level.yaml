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
- - 0.34395969530359594
  - 0.4511500464961737
  - -0.11294307135496559
  - 0.33417187544391913
  - 0.35664265423852376
  - 0.46544637128452193
  - -0.1718673588328026
  - 0.30711321479171083
  - -0.056094374328982
  - 0.6108966351933413
  - 0.05155840922440199
  - 0.6394701007934511
  - -0.01784336012940153
- - 0.04051088529138785
  - 0.07994110553406733
  - -0.010392864583007566
  - 0.03568966405950059
  - 0.01848293488931391
  - 0.02750184112558803
  - 0.004537760668913961
  - 0.01800815109292994
  - 0.03755888386647309
  - -0.13296676861295406
  - 0.03678409086467498
  - -0.13407747185068072
  - 0.05340739869186403
- - 0.5424537817157806
  - 0.47045138364033157
  - -0.20413866217830587
  - 0.5795802686154969
  - 0.5002145619831532
  - 0.42814004429332153
  - -0.235649600607116
  - 0.56978273137438
  - 0.14960480562665449
  - -0.27644627309284997
  - 0.1897037838947289
  - -0.2432478553502189
  - 0.9706168093051074
output:
- 0.8008192856347384
- 0.19409046777811662
- -0.8730828152003541
- 0.07836752847140925
source: runbot train-im
training:
  logs:
  - logs/experiments/walks/sim-tracklevel-seed0-20261218T135012.335712Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed1-20261218T135012.358810Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed2-20261218T135014.898844Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed3-20261218T135014.988225Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed4-20261218T135017.439171Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed5-20261218T135017.441842Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed6-20261218T135019.871631Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed7-20261218T135019.967888Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed8-20261218T135022.369614Z.mcap
  - logs/experiments/walks/sim-tracklevel-seed9-20261218T135022.416318Z.mcap
  method: incremental
  epochs: 60
  train_mse: 0.0021784676267067506
  test_mse: 0.002531343702624035
  restart: 1
  output_bias_centred_by: -0.005394366861863675
