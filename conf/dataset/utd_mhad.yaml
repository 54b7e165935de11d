# UTD-MHAD (Chen, Jafari, Kehtarnavaz, ICIP 2015): a real right-wrist IMU (accel in g, gyro in
# deg/s, 50 Hz, no magnetometer) with a Kinect v1 skeleton, 4 subjects x 21 arm actions x 4 trials.
# Loaded through the recording format (converted on first use under the trace cache). Knobs are
# documented on armtrak_bench.datasets.utd_mhad.UtdMhadDataset; see docs/real_data.md.
#   armtrak-bench dataset=utd_mhad orientation=...     (no magnetometer: a gyro/accel-only source)
#   armtrak-bench dataset=utd_mhad dataset.actions=[3,9,10] dataset.subjects=[1]
_target_: armtrak_bench.datasets.utd_mhad.UtdMhadDataset
root: ""                          # "": <ARMTRAK_DATA>/utd_mhad
actions: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21]
subjects: []                      # []: all (1-4)
trials: []                        # []: all (1-4)
imu_rate_hz: 50.0                 # the IMU's rate is the time base; the skeleton is mapped onto it
min_duration_s: 2.0
sync: auto                        # skeleton clock: auto (estimated from the motion) | stretch (docs/sync_and_calibration.md)
calibrate: false                  # accelerometer scale/bias and gyro bias from still windows (measured: no gain)
