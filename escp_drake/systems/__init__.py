"""Ready-made embedded systems."""

from .attitude import rigid_body_attitude
from .double_integrator import double_integrator
from .torus import torus_kinematics

__all__ = ["torus_kinematics", "double_integrator", "rigid_body_attitude"]
