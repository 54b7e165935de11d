# Sensor saturation, 4-7 s into each trace, at the lowest ranges of a watch-class IMU (BMI160:
# 2 g, 125 deg/s). The gyro clips in brisk free-form motion (>150 deg/s in 1-5% of samples of
# the simulator's free-form traces); the accelerometer only in vigorous gestures (boxing: >2 g in
# 3-8% of samples). The 16 g / 2000 deg/s defaults of faults.Saturation (a phone-class IMU)
# never clip the simulated motions (boxing peaks at about 4 g and 650 deg/s).
name: saturation
seed: 0
transforms:
  - _target_: armtrak_bench.datasets.faults.Saturation
    start_s: 4.0            # differs: the fault window starts 4 s in
    duration_s: 3.0         # differs: and lasts 3 s
    accel_limit_g: 2.0      # differs: a watch-class IMU's lowest range (see above)
    gyro_limit_dps: 125.0   # differs: a watch-class IMU's lowest range (see above)
