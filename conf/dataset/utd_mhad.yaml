# UTD-MHAD (Chen, Jafari, Kehtarnavaz, ICIP 2015): a real right-wrist IMU (accel in g, gyro in
# deg/s, 50 Hz, no magnetometer) with a Kinect v1 skeleton, 4 subjects x 21 arm actions x 4 trials.
# Loaded through the recording format (converted on first use under the trace cache). Knobs are
# documented on armtrak_bench.datasets.utd_mhad.UtdMhadDataset; see docs/real_data.md.
#   armtrak-bench dataset=utd_mhad orientation=...     (no magnetometer: a gyro/accel-only source)
#   armtrak-bench dataset=utd_mhad dataset.actions=[3,9,10] dataset.subjects=[1]
#   armtrak-bench dataset=utd_mhad dataset.sync=stretch dataset.truth_orientation=skeleton   (the earlier constructions)
# Knobs left out take the class defaults; this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.datasets.utd_mhad.UtdMhadDataset
