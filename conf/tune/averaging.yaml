# Tuning grid of the centroid (python -m armtrak_bench.commands.tuning, docs/tuning.md). The settings are the
# product of the lists under grid:, then any settings: entries; the defaults of
# conf/estimator/averaging.yaml are always tried too. Each setting is one pass over the dataset.
# Add a knob by adding a list (e.g. cloud_softness_deg: [0, 5, 10]) or on the command line:
#   --grid averaging.cloud_softness_deg=0,5,10
estimator: averaging
grid:
  cloud_tolerance_deg: [0.0, 10.0, 20.0, 30.0]   # widened clouds: the orientation is never exact on real data
