# Real-time averaging (paper section 4.2) on the lookup table of Algorithm 1, as on the watch.
# Same as averaging.yaml otherwise.
_target_: estimators.averaging.Averaging
grid_spacing_cm: 4.0        # elbow grid spacing on the upper-arm sphere, cm
dt_s: 0.2                   # output step, s
cloud_method: lookup        # exact | lookup
cloud_tolerance_deg: 0.0    # widen clouds for orientation error, degrees
lookup_angle_step_deg: 10.0 # lookup only: Algorithm 1 angle grid step
lookup_quant_deg: 10.0      # lookup only: orientation cell size
lookup_shoulder: angles     # lookup only: angles (paper's Algorithm 1) | grid (elbow grid directions)
prior: null                 # posture prior object (issue 4): weights of the mean
project_to_sphere: false    # false: plain mean of eq. 22
