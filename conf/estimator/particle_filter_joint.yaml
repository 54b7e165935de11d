# Particle filter over the five joint angles and their rates (the formulation the paper reports
# as not converging); orientation + acceleration likelihoods. Online, zero latency.
_target_: estimators.particle_filter_joint.JointParticleFilter
particles: 1000
resampling: systematic
ess_threshold: 0.5
rate_noise: 3.0             # rad/s per sqrt(s), random walk of the joint rates
sigma_orient_deg: 5.0       # orientation likelihood
sigma_accel: 1.0            # m/s^2
v_max: 4.0                  # unused by this filter's propagation (kept for the shared knobs)
init: cloud                 # cloud | uniform
grid_spacing_cm: 4.0        # grid used by init=cloud
dt_s: 0.2
cloud_method: exact
cloud_tolerance_deg: 0.0
lookup_angle_step_deg: 10.0
lookup_quant_deg: 10.0
prior: null
