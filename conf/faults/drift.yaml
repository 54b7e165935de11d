# Slow orientation drift 4-7 s into each trace: the torso view's heading drifts at 5 deg/s
# (15 deg at the end of the window, then re-anchored), and the gyro's bias ramps up by 1 deg/s
# per second about the watch z axis (for orientation sources that integrate the gyro).
# The transform's knobs are the fields of armtrak_bench.datasets.faults.OrientationDrift; only what differs is set.
name: drift
seed: 0
transforms:
  - _target_: armtrak_bench.datasets.faults.OrientationDrift
    start_s: 4.0            # differs: the fault window starts 4 s in
    duration_s: 3.0         # differs: and lasts 3 s
    torso_rate_deg_per_s: 5.0     # differs: 15 deg at the end of the window
    gyro_bias_ramp_dps_per_s: 1.0 # differs: the gyro drifts too (sources that integrate it)
