# ahrs.filters.Mahony through armtrak_bench.ahrs_adapter (ENU already; scalar-first -> last).
_target_: armtrak_bench.ahrs_adapter.MahonyOrientation
facing: fdm
k_p: 1.0
k_i: 0.3
use_mag: true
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
