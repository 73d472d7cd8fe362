"""fishuav_dynamics: the quadrotor model and cascaded velocity controller (SPEC §1–§2).

Public API: :class:`QuadrotorParams`, :func:`simulate`, :class:`Trajectory`, :class:`VehicleBatch`.
"""

from fishuav_dynamics.core.params import QuadrotorParams
from fishuav_dynamics.core.paramspec import ConfigError
from fishuav_dynamics.core.vehicle import KinematicBatch, Trajectory, VehicleBatch, simulate

__all__ = ["ConfigError", "KinematicBatch", "QuadrotorParams", "Trajectory", "VehicleBatch", "simulate"]
