# A ferromagnetic object near the watch 4-7 s into each trace: a hard-iron offset of about 56 uT
# and a soft-iron distortion in the watch frame, ramping in and out over 0.5 s. Affects only
# orientation sources that read the magnetometer.
name: magnetic
seed: 0
transforms:
  - _target_: armtrak_bench.faults.MagneticDisturbance
    start_s: 4.0
    duration_s: 3.0
    offset_ut: [40.0, -25.0, 30.0]
    distortion: [0.3, 0.1, 0.0, 0.1, -0.2, 0.0, 0.0, 0.0, 0.25]
    ramp_s: 0.5
