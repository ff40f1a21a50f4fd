"""The simulated closed loop: plant, sensing, simulator, goal test, sample log and metrics."""
