"""The pair-state HMM: problem and reference decoder, compiled kernels, online decoders and smoother, observations, the cloud-based estimators' front end."""
