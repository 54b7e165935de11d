# sim_quick with a perfect IMU (no noise, offsets or drift): the same motions and ground truth as
# sim_quick (motion and sensor noise have separate seeds), to separate sensor error from the rest.
# Every knob is documented on armtrak_bench.datasets.simulated.SimulatedDataset; see docs/simulator.md.
# Knobs left out take the class defaults; this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.datasets.simulated.SimulatedDataset
name: sim_clean                   # differs: its own name (cache key, tables)
imu:                              # differs: noiseless, ImuSpec().noiseless()
  accel_noise_ug: 0.0
  gyro_noise_dps: 0.0
  accel_offset_mg: 0.0
  gyro_offset_dps: 0.0
  accel_bias_walk_mg: 0.0
  gyro_bias_walk_dps: 0.0
  mag_noise_ut: 0.0
