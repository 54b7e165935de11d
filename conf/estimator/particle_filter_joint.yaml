# Particle filter over the five joint angles and their rates (the formulation the paper reports
# as not converging); orientation + acceleration likelihoods. Online, zero latency.
# The knobs and their defaults are the fields of armtrak_bench.estimators.particle_filter_joint.JointParticleFilter (docs/estimators.md);
# this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.estimators.particle_filter_joint.JointParticleFilter
