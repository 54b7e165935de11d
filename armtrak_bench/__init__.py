"""armtrak-bench: estimators of 3D arm posture from one smartwatch IMU, under one benchmark."""

__version__ = "0.1.0"
