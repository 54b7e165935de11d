"""Running cells, metrics and probabilistic scores, the results store, leaderboards, tuning."""
