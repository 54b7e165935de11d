# Elbow-on-the-sphere particle filter (position + velocity), weighted by soft point-cloud
# membership and the eq. (13) acceleration likelihood; filterpy's resampling schemes driven by the
# run's rng. Online, zero latency.
_target_: estimators.particle_filter.ParticleFilter
particles: 1000
resampling: systematic      # systematic | stratified | residual | multinomial
ess_threshold: 0.5          # resample when ESS < this fraction of the particles
process_noise: 1.0          # m/s^2, acceleration noise of the propagation
sigma_accel: 1.0            # m/s^2, acceleration likelihood
outside_weight: 0.05        # likelihood factor outside the step's cloud (1: ignore clouds)
v_max: 4.0                  # m/s
grid_spacing_cm: 4.0        # grid of the clouds (membership by nearest grid point)
dt_s: 0.2
cloud_method: exact
cloud_tolerance_deg: 0.0
lookup_angle_step_deg: 10.0
lookup_quant_deg: 10.0
prior: null                 # posture prior: weights of the initial particles
