# The reference decoder explicitly (the oracle for fast decoders): same model as viterbi.yaml.
# The knobs and their defaults are the fields of armtrak_bench.estimators.viterbi.Viterbi (docs/estimators.md);
# this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.estimators.viterbi.Viterbi
decoder: reference          # differs: always the plain reference decoder
