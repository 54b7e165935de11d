# Elbow-on-the-sphere particle filter (position + velocity), weighted by soft point-cloud
# membership and the eq. (13) acceleration likelihood; filterpy's resampling schemes driven by the
# run's rng. Online, zero latency.
# The knobs and their defaults are the fields of armtrak_bench.estimators.particle_filter.ParticleFilter (docs/estimators.md);
# this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.estimators.particle_filter.ParticleFilter
