# Sensor saturation, 4-7 s into each trace. Ranges of a fitness-band IMU (2 g, 250 deg/s): the
# 16 g / 2000 deg/s defaults of a phone-class IMU (faults.Saturation) rarely clip arm motion.
name: saturation
seed: 0
transforms:
  - _target_: armtrak_bench.faults.Saturation
    start_s: 4.0
    duration_s: 3.0
    accel_limit_g: 2.0
    gyro_limit_dps: 250.0
