# ahrs.filters.EKF in its ENU mode with a data-estimated field direction; needs a magnetometer.
_target_: armtrak_bench.ahrs_adapter.EkfOrientation
facing: fdm
gyro_noise: 0.3      # rad/s
acc_noise: 0.5       # on the unit vector
mag_noise: 0.8       # on the unit vector
init_s: 0.25
gyro_rule: forward
fdm:
  _target_: armtrak_bench.facing.FacingDetector
  hang_tol_deg: 15.0
  swing_tol_rad_s: 0.6
  accel_tol: 0.5
  redetect: false     # true: later hangs update the yaw (turning users)
  window_s: 0.5
  mode: hang_then_motion   # hang | motion (forearm heading) | hang_then_motion (motion where no hang)
  motion_offset_deg: 0.0   # forearm's mean heading in the torso frame (0: straight ahead)
  motion_feasibility: true # keep the motion yaw among those with the most feasible clouds
