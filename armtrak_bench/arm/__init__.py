"""The arm model: frames, the five-angle model, the elbow grid, point clouds, posture priors."""
