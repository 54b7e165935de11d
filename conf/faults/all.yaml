# Everything at once, 4-7 s into each trace (order: sensor faults, then the view's faults; the
# empty cloud comes last in 6-7 s so that it is not rotated by the others).
name: all
seed: 0
transforms:
  - _target_: armtrak_bench.faults.DropSamples
    start_s: 4.0
    duration_s: 3.0
    probability: 0.3
  - _target_: armtrak_bench.faults.DropBurst
    start_s: 5.0
    duration_s: 0.5
  - _target_: armtrak_bench.faults.ClockJitter
    start_s: 4.0
    duration_s: 3.0
    sigma_ms: 2.0
  - _target_: armtrak_bench.faults.Saturation
    start_s: 4.0
    duration_s: 3.0
    accel_limit_g: 2.0
    gyro_limit_dps: 125.0
  - _target_: armtrak_bench.faults.MagneticDisturbance
    start_s: 4.0
    duration_s: 3.0
  - _target_: armtrak_bench.faults.OrientationDrift
    start_s: 4.0
    duration_s: 3.0
    torso_rate_deg_per_s: 5.0
    gyro_bias_ramp_dps_per_s: 1.0
  - _target_: armtrak_bench.faults.CloudMiss
    start_s: 4.0
    duration_s: 2.0
    angle_deg: 120.0
  - _target_: armtrak_bench.faults.EmptyCloud
    start_s: 6.0
    duration_s: 1.0
