# sim_quick with users who turn: yaw steps about twice a minute and a slow drift (issue 4, FDM).
# Every knob is documented on armtrak_bench.datasets.simulated.SimulatedDataset; see docs/simulator.md.
# Knobs left out take the class defaults; this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.datasets.simulated.SimulatedDataset
name: sim_turning                 # differs: its own name (cache key, tables)
turn_rate_per_min: 2.0            # differs: yaw steps about twice a minute
yaw_drift_deg_per_min: 5.0        # differs: and a slow facing drift
