# Plain gyro integration from a TRIAD start (drifts with the gyro bias), then the facing step.
_target_: armtrak_bench.orientation.GyroOrientation
facing: fdm          # fdm (facing-direction module) | oracle (true torso yaw; needs use_mag)
use_mag: true        # magnetometer for the initial heading, if the trace has one
init_s: 0.25
gyro_rule: forward   # forward (simulator convention) | trapezoid (instantaneous-rate gyros)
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
