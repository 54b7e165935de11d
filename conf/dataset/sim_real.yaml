# The simulator made to behave like the real recordings (issue 14, item 5): sim_quick's users and
# sessions, with torso motion, a mis-mounted watch, a Kinect-like ground truth on its own clock,
# recordings that start in motion, and the below-shoulder session at the free-form tempo.
# Every number below is MEASURED from the real data, none was tuned on estimator errors:
#   python -m armtrak_bench.commands.torso_motion            (reads $ARMTRAK_DATA/mocap and utd_mhad)
#   python -m armtrak_bench.commands.torso_motion --posture  (posture: the mocap performers named below)
# prints them (torso: the 27 motion-capture clips; truth, clock, mounting: the 335 UTD-MHAD trials).
# Every knob is documented on armtrak_bench.datasets.simulated.SimulatedDataset (torso:
# armtrak_bench.simulation.torso_motion.TorsoSpec, truth_skeleton: armtrak_bench.datasets.skeleton.SkeletonTruthSpec);
# see docs/simulator.md, section "sim_real".
# Knobs left out take the class defaults; this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.datasets.simulated.SimulatedDataset
name: sim_real                        # differs: its own name (cache key, tables)
start_in_motion: true                 # differs: UTD-MHAD trials and mocap clips start moving (no still hang)
below_shoulder_free_form_steps: true  # differs: the below-shoulder session at the free-form tempo
mounting_error_deg: 16.4              # differs: UTD-MHAD, |sensor x tilt - skeleton forearm tilt| at rest (median 10.0 deg), solved for the per-axis rms over the trials' hang angles
torso:
  walking_fraction: 0.24              # differs: mocap, share of clip time with hip speed > 0.3 m/s (11 of 27 clips)
  step_hz: 1.875                      # differs: mocap walking clips, median peak of the hip's vertical acceleration spectrum (1-3.5 Hz)
  bounce_m: 0.0187                    # differs: mocap walking clips, median vertical bounce amplitude at that peak
  sway_m: 0.0279                      # differs: mocap walking clips, median lateral sway amplitude (peak 0.4-1.8 Hz)
  wander_rms_m: 0.0274                # differs: mocap standing clips, median rms of the horizontal hip position
  wander_accel_rms: 0.855             # differs: mocap standing clips, median rms of the horizontal hip acceleration
  lean_rms_deg: 3.22                  # differs: mocap, median rms of the spine's pitch and roll
  lean_accel_rms_dps2: 292.0          # differs: mocap, median rms of their angular acceleration
  yaw_rate_rms_dps: 30.2              # differs: mocap, median rms of the shoulder line's yaw rate
  yaw_accel_rms_dps2: 437.0           # differs: mocap, median rms of its yaw acceleration
truth_skeleton:
  joint_noise_m: 0.0071               # differs: UTD-MHAD Kinect, frame-to-frame bone-length jitter / sqrt(2), median
  joint_slow_error_m: 0.0092          # differs: UTD-MHAD Kinect, slow (0.5-s median) bone-length variation / sqrt(2), median
  rate_hz: 19.0                       # differs: UTD-MHAD Kinect, effective skeleton rate, median 18.99 fps
  clock_offset_sd_s: 0.0094           # differs: UTD-MHAD, median standard error of the estimated IMU/skeleton offset (sync.py)
  clock_jitter_s: 0.0096              # differs: UTD-MHAD Kinect, frames on a 30 Hz clock with drops: (1/30)/sqrt(12)
posture:                              # differs: mocap, the arm-posture distribution of half the performers (CMU 2, 5, 7, 13, 135; the rest and UTD-MHAD held out)
  mean_x: [-0.514, -0.343, -0.542, -0.155, 0.395]   # differs: python -m armtrak_bench.commands.torso_motion --posture, mean of the joint angles' free coordinate x (theta1..theta5)
  cov_x:                              # differs: the same command, their covariance
    - [0.746, 0.112, 0.290, -0.126, 0.261]
    - [0.112, 0.196, 0.077, -0.017, 0.083]
    - [0.290, 0.077, 0.482, 0.076, 0.004]
    - [-0.126, -0.017, 0.076, 0.248, -0.139]
    - [0.261, 0.083, 0.004, -0.139, 0.477]
  step_x: 0.518                       # differs: the same command, the knot step in x at which the walk moves the wrist as far per knot (rms) as today's walk does (0.369 m); today's x step 0.755 would move it 0.486 m, the law sitting mid-range where x is steep
