# Clock jitter: timestamps of every stream off by 2 ms rms (clipped to keep the sample order),
# 4-7 s into each trace. Sample values are untouched.
# The transform's knobs are the fields of armtrak_bench.datasets.faults.ClockJitter; only what differs is set.
name: jitter
seed: 0
transforms:
  - _target_: armtrak_bench.datasets.faults.ClockJitter
    start_s: 4.0            # differs: the fault window starts 4 s in
    duration_s: 3.0         # differs: and lasts 3 s
