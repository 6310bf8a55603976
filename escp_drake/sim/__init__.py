"""Simulation and display: the Drake Simulator diagram that validates an answer, and Meshcat."""
