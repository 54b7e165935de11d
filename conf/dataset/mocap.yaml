# Real human motion (27 BVH clips: CMU and Bandai Namco) with the watch IMU synthesised from it.
# Every knob is documented on armtrak_bench.datasets.mocap.MocapDataset; see docs/real_data.md.
#   armtrak-bench dataset=mocap
#   armtrak-bench dataset=mocap dataset.root=/path/to/clips dataset.units=cm   (your own BVH files)
_target_: armtrak_bench.datasets.mocap.MocapDataset
root: ""                    # "": <ARMTRAK_DATA>/mocap
files: []                   # []: every clip of manifest.csv, then any other .bvh (needs units)
units: ""                   # units of files the manifest does not list: m | cm | mm | inch | cmu
fps: 0.0                    # their frame rate (0: the file's Frame Time)
up_axis: y
arm: auto                   # left | right (mirrored) | auto ('right hand' in the name/description)
position_mode: root_adds    # how BVH position channels combine with OFFSETs
dorsal_axis: []             # []: the rig's calibrated back-of-hand axis (mocap.RIGS)
lowpass_hz: 10.0            # zero-phase low-pass on the joints before differentiation (0: off)
lead_in_speed_mps: 8.0      # drop T-pose lead-in frames faster than this ...
lead_in_max_s: 0.5          # ... within the first half second
min_fps: 50.0               # sources below this are flagged meta.low_fps
arm_tolerance_cm: 0.5       # skeleton vs manifest arm lengths
seed: 0
imu:                        # the same watch-class IMU as the simulator (sim_quick.yaml)
  imu_rate_hz: 200.0
  mag_rate_hz: 100.0
  accel_noise_ug: 180.0
  gyro_noise_dps: 0.008
  accel_offset_mg: 20.0
  gyro_offset_dps: 0.1
  accel_bias_walk_mg: 0.1
  gyro_bias_walk_dps: 0.002
  mag_noise_ut: 0.6
  mag_field_ut: 48.0
  mag_inclination_deg: 64.0
