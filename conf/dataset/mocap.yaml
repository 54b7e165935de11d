# Real human motion (27 BVH clips: CMU and Bandai Namco) with the watch IMU synthesised from it.
# Every knob is documented on armtrak_bench.datasets.mocap.MocapDataset; see docs/real_data.md.
#   armtrak-bench dataset=mocap
#   armtrak-bench dataset=mocap dataset.root=/path/to/clips dataset.units=cm   (your own BVH files)
# Knobs left out take the class defaults; this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.datasets.mocap.MocapDataset
