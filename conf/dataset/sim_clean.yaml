# sim_quick with a perfect IMU (no noise, offsets or drift): the same motions and ground truth as
# sim_quick (motion and sensor noise have separate seeds), to separate sensor error from the rest.
# Every knob is documented on armtrak_bench.datasets.simulated.SimulatedDataset; see docs/simulator.md.
_target_: armtrak_bench.datasets.simulated.SimulatedDataset
name: sim_clean
n_users: 2
sessions: [free_form, below_shoulder, gestures]
free_form_s: 60.0
below_shoulder_s: 60.0
session_repeats: 1
gestures: [eating, boxing, circle]
gesture_repetitions: 1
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
imu:                        # noiseless: ImuSpec().noiseless()
  imu_rate_hz: 200.0
  mag_rate_hz: 100.0
  accel_noise_ug: 0.0
  gyro_noise_dps: 0.0
  accel_offset_mg: 0.0
  gyro_offset_dps: 0.0
  accel_bias_walk_mg: 0.0
  gyro_bias_walk_dps: 0.0
  mag_noise_ut: 0.0
  mag_field_ut: 48.0
  mag_inclination_deg: 64.0
