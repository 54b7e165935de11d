# Clock jitter: timestamps of every stream off by 2 ms rms (clipped to keep the sample order),
# 4-7 s into each trace. Sample values are untouched.
name: jitter
seed: 0
transforms:
  - _target_: armtrak_bench.faults.ClockJitter
    start_s: 4.0
    duration_s: 3.0
    sigma_ms: 2.0
