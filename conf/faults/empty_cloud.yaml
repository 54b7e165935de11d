# An empty point cloud: 4-7 s into each trace the torso view reports a watch orientation no
# posture in the range of motion produces (faults.UNREACHABLE_ROTVEC_DEG), so every cloud is empty.
# The transform's knobs are the fields of armtrak_bench.datasets.faults.EmptyCloud; only what differs is set.
name: empty_cloud
seed: 0
transforms:
  - _target_: armtrak_bench.datasets.faults.EmptyCloud
    start_s: 4.0            # differs: the fault window starts 4 s in
    duration_s: 3.0         # differs: and lasts 3 s
