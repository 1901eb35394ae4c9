"""Simulation: a 6-DOF quadcopter and simulated sensors behind the same interfaces as the Pi hardware."""
