"""Closing the loop: E-SCP as a Drake system that replans from the measured state, and closed-loop diagrams."""
