# Paper section 2.3 baseline: gyro-integrated orientation, gravity removed, acceleration
# integrated twice at the IMU rate from rest. Diverges by design (docs/estimators.md).
_target_: estimators.double_integration.DoubleIntegration
output_dt_s: 0.2        # seconds between output estimates (integration runs at the IMU rate)
start_spacing_cm: 4.0   # grid of the cloud whose centroid is the start posture
