# Truth outside the point cloud: the torso view's heading is off by 120 degrees 4-7 s into each
# trace, so the clouds are built for a forearm pointing elsewhere and miss the true elbow.
# The transform's knobs are the fields of armtrak_bench.datasets.faults.CloudMiss; only what differs is set.
name: cloud_miss
seed: 0
transforms:
  - _target_: armtrak_bench.datasets.faults.CloudMiss
    start_s: 4.0            # differs: the fault window starts 4 s in
    duration_s: 3.0         # differs: and lasts 3 s
