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
- - 0.2722615312105961
  - 0.42877486903354395
  - -0.0469523722728297
  - 0.28259594947697114
  - 0.2583823711574858
  - 0.4642485072200018
  - -0.04140664133568738
  - 0.2410706809945921
  - 0.032512864920184445
  - 0.4005669452236442
  - 0.0810148023576902
  - 0.3922067383596427
  - 0.07734654535894916
- - 0.02383068112818374
  - 0.053783104234753916
  - 0.022424957802011793
  - 0.0190299952903028
  - 0.0073210757004340595
  - 0.008047835835169258
  - 0.03850807146635502
  - 0.008029256475582659
  - 0.057244584230494
  - -0.14873015328323444
  - 0.04164305966413533
  - -0.15541417853566877
  - 0.05419096945738148
- - 0.6074267372760401
  - 0.406884388967367
  - -0.11983161033782723
  - 0.6227475186345502
  - 0.5557493761904753
  - 0.4008907309605364
  - -0.08321861603208078
  - 0.5946480981475114
  - 0.07004710185667237
  - -0.38848719877432564
  - 0.08608161235509497
  - -0.40005782356169656
  - 1.063620147267016
output:
- 0.5872596450336875
- 0.20758263743409539
- -0.7592147464948524
- 0.2177530908206025
source: runbot train-im
training:
  logs:
  - logs/walks-new/walks/sim-tracklevel-seed0-20261217T073937.747237Z.mcap
  - logs/walks-new/walks/sim-tracklevel-seed1-20261217T073938.018373Z.mcap
  - logs/walks-new/walks/sim-tracklevel-seed2-20261217T073941.383606Z.mcap
  - logs/walks-new/walks/sim-tracklevel-seed3-20261217T073942.878730Z.mcap
  - logs/walks-new/walks/sim-tracklevel-seed4-20261217T073945.987900Z.mcap
  - logs/walks-new/walks/sim-tracklevel-seed5-20261217T073947.091809Z.mcap
  - logs/walks-new/walks/sim-tracklevel-seed6-20261217T073950.532599Z.mcap
  - logs/walks-new/walks/sim-tracklevel-seed7-20261217T073952.574053Z.mcap
  - logs/walks-new/walks/sim-tracklevel-seed8-20261217T073955.321914Z.mcap
  - logs/walks-new/walks/sim-tracklevel-seed9-20261217T073956.762911Z.mcap
  method: incremental
  epochs: 60
  train_mse: 0.006038751921176674
  test_mse: 0.005903254968472617
  restart: 1
  output_bias_centred_by: -0.0041363521697847655
