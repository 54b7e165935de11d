# The default dataset: small enough that the whole default suite runs in minutes on 2 cores.
# 2 virtual users x (one 60-s free-form trace, one 60-s below-shoulder trace, 3 gesture traces).
# Every knob is documented on armtrak_bench.datasets.simulated.SimulatedDataset; see docs/simulator.md.
# Knobs left out take the class defaults; this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.datasets.simulated.SimulatedDataset
