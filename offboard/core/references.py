"""Load and vehicle references (pure): one import point for the runner and the mission schema.

The code lives in ``offboard.core.trajectories`` (load trajectories: hold, waypoint, circle, take-off,
land) and ``offboard.core.formation`` (vehicle references from the cable geometry, corrected
eq. 19-23, and the circle feasibility check); see their docstrings.
"""

from offboard.core.formation import (
    FD_STEP_S,
    GRAVITY_M_S2,
    MAX_VEHICLES,
    CircleCheck,
    Formation,
    VehicleRef,
    check_circle,
    circle_tilt_rad,
    min_vehicle_radius_m,
    vehicle_references,
    vehicles_from_load,
)
from offboard.core.trajectories import (
    ON_FLOOR_TOLERANCE_M,
    PEAK_SPEED_FACTOR,
    PROFILES,
    Circle,
    Hold,
    Land,
    LoadReference,
    TakeOff,
    Trajectory,
    Waypoint,
)

__all__ = [
    "FD_STEP_S", "GRAVITY_M_S2", "MAX_VEHICLES", "CircleCheck", "Formation", "VehicleRef",
    "check_circle", "circle_tilt_rad", "min_vehicle_radius_m", "vehicle_references",
    "vehicles_from_load", "ON_FLOOR_TOLERANCE_M", "PEAK_SPEED_FACTOR", "PROFILES", "Circle",
    "Hold", "Land", "LoadReference", "TakeOff", "Trajectory", "Waypoint",
]
