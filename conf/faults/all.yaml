# Everything at once, 4-7 s into each trace (order: sensor faults, then the view's faults; the
# empty cloud comes last in 6-7 s so that it is not rotated by the others).
# Each transform's knobs are the fields of its armtrak_bench.datasets.faults class; only what differs is set.
name: all
seed: 0
transforms:
  - _target_: armtrak_bench.datasets.faults.DropSamples
    start_s: 4.0            # differs: the fault window starts 4 s in
    duration_s: 3.0         # differs: and lasts 3 s
    probability: 0.3        # differs: milder than alone (dropout), other faults act too
  - _target_: armtrak_bench.datasets.faults.DropBurst
    start_s: 5.0            # differs: a 0.5 s burst inside the window
    duration_s: 0.5         # differs: a 0.5 s burst inside the window
  - _target_: armtrak_bench.datasets.faults.ClockJitter
    start_s: 4.0            # differs: the fault window starts 4 s in
    duration_s: 3.0         # differs: and lasts 3 s
  - _target_: armtrak_bench.datasets.faults.Saturation
    start_s: 4.0            # differs: the fault window starts 4 s in
    duration_s: 3.0         # differs: and lasts 3 s
    accel_limit_g: 2.0      # differs: a watch-class IMU's lowest range (saturation.yaml)
    gyro_limit_dps: 125.0   # differs: a watch-class IMU's lowest range (saturation.yaml)
  - _target_: armtrak_bench.datasets.faults.MagneticDisturbance
    start_s: 4.0            # differs: the fault window starts 4 s in
    duration_s: 3.0         # differs: and lasts 3 s
  - _target_: armtrak_bench.datasets.faults.OrientationDrift
    start_s: 4.0            # differs: the fault window starts 4 s in
    duration_s: 3.0         # differs: and lasts 3 s
    torso_rate_deg_per_s: 5.0     # differs: 15 deg at the end of the window
    gyro_bias_ramp_dps_per_s: 1.0 # differs: the gyro drifts too (sources that integrate it)
  - _target_: armtrak_bench.datasets.faults.CloudMiss
    start_s: 4.0            # differs: the fault window starts 4 s in
    duration_s: 2.0         # differs: ends before the empty cloud's 6-7 s
  - _target_: armtrak_bench.datasets.faults.EmptyCloud
    start_s: 6.0            # differs: last, in 6-7 s, so that the others do not rotate it
    duration_s: 1.0         # differs: last, in 6-7 s, so that the others do not rotate it
