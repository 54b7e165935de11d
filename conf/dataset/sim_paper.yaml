# The paper's protocol (ArmTrak, MobiSys 2016): 8 users; 3-minute free-form and below-shoulder
# sessions; 9 gestures x 10 repetitions per user (8 x (2 + 90) = 736 traces).
# Every knob is documented on armtrak_bench.datasets.simulated.SimulatedDataset; see docs/simulator.md.
# Knobs left out take the class defaults; this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.datasets.simulated.SimulatedDataset
name: sim_paper                   # differs: its own name (cache key, tables)
n_users: 8                        # differs: the paper's 8 users
free_form_s: 180.0                # differs: the paper's 3-minute sessions
below_shoulder_s: 180.0           # differs: the paper's 3-minute sessions
gestures: [eating, drinking, boxing, basketball, weight_lifting, circle, triangle, square, digits]  # differs: the paper's 9 gestures
gesture_repetitions: 10           # differs: the paper's 10 repetitions
