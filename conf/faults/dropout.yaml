# Lost samples (e.g. a congested Bluetooth link): half the samples of every stream lost at random
# for 1.5 s, then a 1.5 s burst with nothing at all. The window is 4-7 s into each trace.
name: dropout
seed: 0
transforms:
  - _target_: armtrak_bench.faults.DropSamples
    start_s: 4.0
    duration_s: 1.5
    probability: 0.5
  - _target_: armtrak_bench.faults.DropBurst
    start_s: 5.5
    duration_s: 1.5
