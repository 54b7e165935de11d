# The reference decoder explicitly (the oracle for fast decoders): same model as viterbi.yaml.
_target_: estimators.viterbi.Viterbi
decoder: reference          # always the plain reference decoder
grid_spacing_cm: 4.0        # elbow grid spacing on the upper-arm sphere, cm
dt_s: 0.2                   # HMM step, s (the paper's 5 Hz)
v_max: 2.0                  # largest elbow speed, m/s
sigma_accel: 0.7            # per-axis residual std, m/s^2 (measured at 4 cm)
cloud_method: exact         # exact | lookup
cloud_tolerance_deg: 0.0    # widen clouds for orientation error, degrees
lookup_angle_step_deg: 10.0 # lookup only: Algorithm 1 angle grid step
lookup_quant_deg: 10.0      # lookup only: orientation cell size
lookup_shoulder: angles     # lookup only: angles (paper's Algorithm 1) | grid (elbow grid directions)
prior: null                 # posture prior object (issue 4)
prior_weight: 0.0           # weight of the prior's log density
memory_budget_gb: 4.0       # refuse larger lattices before allocating
