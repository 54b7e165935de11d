# The watch's own sensor fusion: the recording's fused rotation vector (Trace.fused), kind from
# meta.json "rotation_vector_kind" (rotation_vector: ENU with a magnetometer heading;
# game_rotation_vector: arbitrary drifting heading, facing must be fdm). Refuses traces without it.
#   armtrak-bench dataset=sim_quick +dataset.fused.kind=game_rotation_vector orientation=fused
_target_: armtrak_bench.orientation.FusedOrientation
facing: fdm          # fdm (facing-direction module) | oracle (true torso yaw; rotation_vector kind only)
latency_s: null      # null: estimate the fused stream's delay per trace from the gyro; or seconds
max_latency_s: 0.2   # largest delay the estimate considers, s
use_heading: true    # false: treat a rotation_vector's heading as arbitrary (like the game kind)
init_s: 0.25         # unused by this source (shared knob of the estimated sources)
gyro_rule: forward   # the gyro's sample-time convention, for the delay estimate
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
