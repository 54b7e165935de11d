# Beam search over the pair-state lattice: the K best pair states survive each step.
# Offline (lag_steps: null) or online with a fixed lag. K >= states per step is full Viterbi.
# The knobs and their defaults are the fields of armtrak_bench.estimators.beam_search.BeamSearch (docs/estimators.md);
# this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.estimators.beam_search.BeamSearch
