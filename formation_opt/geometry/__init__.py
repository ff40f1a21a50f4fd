"""Obstacle geometry: circles, moving circles and convex polygons, distances and the compiled kernels."""
