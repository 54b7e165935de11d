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
  - _self_

# The default run decodes on the 2 cm elbow grid (issue 18 item 4): the three MAP decoders gain
# 2.2-3.5 cm of median wrist error against the classes' 4 cm, and the whole suite runs in about a
# minute on a 2-core machine (docs/hmm_performance.md, "Choice of the default grid spacing").
# The smoother stays at its class's 4 cm: at 2 cm it is no better (12.36 -> 12.63 cm) for 23x its
# time and a 2.7 GB lattice. The classes keep 4 cm, the grid of every stored real-data table and
# tuned config (conf/suite/real.yaml and conf/estimator/tuned/ are unchanged).
estimators:
  averaging: {grid_spacing_cm: 2.0}
  viterbi: {grid_spacing_cm: 2.0}
  fixed_lag_viterbi: {grid_spacing_cm: 2.0}
  beam_search: {grid_spacing_cm: 2.0}
  particle_filter: {grid_spacing_cm: 2.0}
