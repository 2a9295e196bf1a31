"""Outer-loop control (eq. 13, 16 with the sign derived, 17, 14). Pure: numbers in, numbers out."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class AttitudeSetpoint:
    """Attitude and collective thrust for one vehicle, ENU world / FLU body.

    roll_rad, pitch_rad, yaw_rad: ZYX Euler angles (rad); positive pitch is nose down, yaw 0 is
    nose east, yaw pi/2 nose north. thrust: normalised collective thrust, 0..1 (PX4 style).
    """

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust: float
