# The default suite: every estimator built so far, with the knobs of its conf/estimator/NAME.yaml.
# Override a knob inside the suite with suite.estimators.NAME.KNOB=VALUE.
defaults:
  - /estimator@estimators.double_integration: double_integration
  - /estimator@estimators.averaging: averaging
  - /estimator@estimators.viterbi: viterbi
  - /estimator@estimators.fixed_lag_viterbi: fixed_lag_viterbi
  - /estimator@estimators.beam_search: beam_search
  - /estimator@estimators.smoother: smoother
  - /estimator@estimators.particle_filter: particle_filter
