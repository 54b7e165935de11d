# viterbi tuned on mocap with orientation=oracle: the setting of conf/tune/viterbi.yaml
# (3 settings, from conf/estimator/viterbi.yaml) with the lowest mean_median_p90
# (mean of the elbow and wrist medians and 90th percentiles) over all 9 users' pooled steps: elbow median 14.37 / p90 30.52 cm, wrist median 14.37 / p90 30.52 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_mocap_oracle_mean_median_p90_viterbi_for_prior.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=mocap orientation=oracle --estimators averaging viterbi --grid averaging.cloud_softness_deg=0,5,10 --criterion mean_median_p90 --tag viterbi_for_prior --no-progress
# Use:
#   armtrak-bench estimator=tuned/mocap_oracle_mean_median_p90_viterbi_for_prior/viterbi dataset=mocap orientation=oracle
_target_: armtrak_bench.estimators.viterbi.Viterbi
