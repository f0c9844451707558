# Gait profiles of the reflexive leg network (docs/robot.md §2.6).
# Thresholds in degrees, gains in volts; omitted fields take the GaitProfile defaults.
default:      # cGaitProfile() constructor; the profile §6a measured walking in MuJoCo
  min_hip: 78.0
  max_hip: 100.0
  min_knee: 115.0
  max_knee: 175.0
  gain_hip: 2.2
  gain_knee: 1.8
runbot2_sim:  # RunbotANNController / MuscleRunbotController in the RunBot II lpzrobots sim
  min_hip: 85.0
  max_hip: 95.0
  min_knee: 110.0
  max_knee: 175.0
  gain_hip: 1.6
  gain_knee: 1.55
