"""Foundations: typed errors, the robot state, frame conversions. Imports nothing else of pedibench."""
