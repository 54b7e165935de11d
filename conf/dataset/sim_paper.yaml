# The paper's protocol (ArmTrak, MobiSys 2016): 8 users; 3-minute free-form and below-shoulder
# sessions; 9 gestures x 10 repetitions per user (8 x (2 + 90) = 736 traces).
# Every knob is documented on armtrak_bench.datasets.simulated.SimulatedDataset; see docs/simulator.md.
_target_: armtrak_bench.datasets.simulated.SimulatedDataset
name: sim_paper
n_users: 8
sessions: [free_form, below_shoulder, gestures]
free_form_s: 180.0
below_shoulder_s: 180.0
session_repeats: 1
gestures: [eating, drinking, boxing, basketball, weight_lifting, circle, triangle, square, digits]
gesture_repetitions: 10
seed: 0
facing_yaw_deg: null        # null: a random facing yaw per trace
turn_rate_per_min: 0.0      # torso turns (yaw steps) per minute; 0: none
turn_step_deg: 60.0
turn_duration_s: 1.5
yaw_drift_deg_per_min: 0.0  # slow facing drift; 0: none
hang_s: 1.5
upper_arm_m: [0.26, 0.34]
forearm_m: [0.22, 0.29]
cache: true
imu:                        # a watch-class IMU (BMI160 / BMM150 figures)
  imu_rate_hz: 200.0
  mag_rate_hz: 100.0
  accel_noise_ug: 180.0     # ug/sqrt(Hz)
  gyro_noise_dps: 0.008     # deg/s/sqrt(Hz)
  accel_offset_mg: 20.0     # per-trace offset std, mg
  gyro_offset_dps: 0.1      # per-trace zero-rate offset std after stationary calibration, deg/s
  accel_bias_walk_mg: 0.1   # mg/sqrt(s)
  gyro_bias_walk_dps: 0.002 # deg/s/sqrt(s)
  mag_noise_ut: 0.6         # uT rms
  mag_field_ut: 48.0
  mag_inclination_deg: 64.0
