# A ferromagnetic object near the watch 4-7 s into each trace: a hard-iron offset of about 56 uT
# and a soft-iron distortion in the watch frame, ramping in and out over 0.5 s. Affects only
# orientation sources that read the magnetometer.
# The transform's knobs are the fields of armtrak_bench.datasets.faults.MagneticDisturbance; only what differs is set.
name: magnetic
seed: 0
transforms:
  - _target_: armtrak_bench.datasets.faults.MagneticDisturbance
    start_s: 4.0            # differs: the fault window starts 4 s in
    duration_s: 3.0         # differs: and lasts 3 s
