"""Robots as they are: the safety filter, its barriers and QPs, robot models and limits."""
