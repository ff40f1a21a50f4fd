"""Path planning of the leader centroid: the paper's APF, the grid planner and the formation's path."""
