# @package _global_
# Accuracy/latency sweep of the HMM family (paper Fig. 13, 14 and Table 2): full Viterbi, fixed-lag
# Viterbi at lags 0 (instantaneous traceback) to 5 s, beam search at widths 20 to 1000 (offline)
# and online, with real-time averaging (the centroid) as the zero-latency baseline. One job per
# seed; every estimator of a job shares each trace's orientation view.
#   armtrak-bench -m experiment=hmm_latency                         # sim_quick, seeds 0 and 1
#   armtrak-bench -m experiment=hmm_latency hmm_grid_cm=8 dataset.free_form_s=20   # quicker
#   armtrak-bench-report tables results/runs/cells --name hmm_latency    (docs/experiments.md)
defaults:
  - /estimator@suite.estimators.averaging: averaging
  - /estimator@suite.estimators.viterbi: viterbi
  - /estimator@suite.estimators.fixed_lag_L0: fixed_lag_viterbi
  - /estimator@suite.estimators.fixed_lag_L1: fixed_lag_viterbi
  - /estimator@suite.estimators.fixed_lag_L5: fixed_lag_viterbi
  - /estimator@suite.estimators.fixed_lag_L10: fixed_lag_viterbi
  - /estimator@suite.estimators.fixed_lag_L25: fixed_lag_viterbi
  - /estimator@suite.estimators.beam_K20: beam_search
  - /estimator@suite.estimators.beam_K100: beam_search
  - /estimator@suite.estimators.beam_K1000: beam_search
  - /estimator@suite.estimators.beam_online_K200_L10: beam_search_online
  - override /suite: null
  - _self_

hmm_grid_cm: 6.0        # elbow grid spacing of every estimator of the sweep, cm

suite:
  estimators:
    averaging: {grid_spacing_cm: "${hmm_grid_cm}"}
    viterbi: {grid_spacing_cm: "${hmm_grid_cm}", decoder: fast}
    fixed_lag_L0: {grid_spacing_cm: "${hmm_grid_cm}", lag_steps: 0}
    fixed_lag_L1: {grid_spacing_cm: "${hmm_grid_cm}", lag_steps: 1}
    fixed_lag_L5: {grid_spacing_cm: "${hmm_grid_cm}", lag_steps: 5}
    fixed_lag_L10: {grid_spacing_cm: "${hmm_grid_cm}", lag_steps: 10}
    fixed_lag_L25: {grid_spacing_cm: "${hmm_grid_cm}", lag_steps: 25}
    beam_K20: {grid_spacing_cm: "${hmm_grid_cm}", beam_width: 20}
    beam_K100: {grid_spacing_cm: "${hmm_grid_cm}", beam_width: 100}
    beam_K1000: {grid_spacing_cm: "${hmm_grid_cm}", beam_width: 1000}
    beam_online_K200_L10: {grid_spacing_cm: "${hmm_grid_cm}"}

hydra:
  sweeper:
    params:
      seed: 0,1
