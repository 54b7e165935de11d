# Ground-truth watch orientation in TCS with an optional smooth error (simulation and mocap only).
_target_: armtrak_bench.orientation.OracleOrientation
noise_deg: 0.0      # rms orientation error, degrees
corr_time_s: 2.0    # correlation time of that error, seconds
