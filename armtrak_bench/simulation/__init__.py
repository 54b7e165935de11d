"""The simulator: joint-angle motion generators and IMU synthesis."""
