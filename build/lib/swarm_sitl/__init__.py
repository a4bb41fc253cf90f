"""Simulation side: vehicle dynamics, scenarios, radio medium, clocks and the SITL launcher."""
