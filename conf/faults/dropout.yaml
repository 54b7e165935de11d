# Lost samples (e.g. a congested Bluetooth link): half the samples of every stream lost at random
# for 1.5 s, then a 1.5 s burst with nothing at all. The window is 4-7 s into each trace.
# Each transform's knobs are the fields of its armtrak_bench.datasets.faults class; only what differs is set.
name: dropout
seed: 0
transforms:
  - _target_: armtrak_bench.datasets.faults.DropSamples
    start_s: 4.0            # differs: the fault window starts 4 s in
    duration_s: 1.5         # differs: the first half of the window
    probability: 0.5        # differs: half the samples lost
  - _target_: armtrak_bench.datasets.faults.DropBurst
    start_s: 5.5            # differs: the second half of the window
    duration_s: 1.5         # differs: the second half of the window
