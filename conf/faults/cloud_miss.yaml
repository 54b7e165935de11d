# Truth outside the point cloud: the torso view's heading is off by 120 degrees 4-7 s into each
# trace, so the clouds are built for a forearm pointing elsewhere and miss the true elbow.
name: cloud_miss
seed: 0
transforms:
  - _target_: armtrak_bench.faults.CloudMiss
    start_s: 4.0
    duration_s: 3.0
    angle_deg: 120.0
    axis_tcs: [0.0, 0.0, 1.0]
