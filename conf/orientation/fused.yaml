# The watch's own sensor fusion: the recording's fused rotation vector (Trace.fused), kind from
# meta.json "rotation_vector_kind" (rotation_vector: ENU with a magnetometer heading;
# game_rotation_vector: arbitrary drifting heading, facing must be fdm). Refuses traces without it.
#   armtrak-bench dataset=sim_quick dataset.fused.kind=game_rotation_vector orientation=fused
# Every knob is a field of armtrak_bench.orientation.sources.FusedOrientation, with its docstring;
# orientation.fdm.KNOB sets those of the facing detector (armtrak_bench.orientation.facing.FacingDetector).
# This file sets only what deliberately differs from the class (# differs: why).
_target_: armtrak_bench.orientation.sources.FusedOrientation
