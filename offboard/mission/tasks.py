"""Mission tasks: one pydantic model per kind (takeoff, hold, waypoint, circle, land).

Every position in a task is a position of the load (the paper's references are the load's).
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import (
    Field,
)

from offboard.mission.fields import Number, OnOff, Text, Vec2, Vec3, _Model, _doc

# --------------------------------------------------------------------------------------------
# Tasks
# --------------------------------------------------------------------------------------------


class Switch(_Model):
    """A timed change of the swing control inside a task."""

    at_s: Number = Field(..., ge=0, **_doc(
        "Time from the start of the task; within the task's duration, increasing."))
    swing_control: OnOff = Field(..., **_doc("New swing-control state.", type_="on | off"))


class TaskBase(_Model):
    """Fields every task has, whatever its kind."""

    name: Text | None = Field(None, min_length=1, max_length=64, **_doc(
        "Label for logs and plots; unique if given."))
    swing_control: OnOff = Field(False, **_doc(
        "Swing damping (eq. 16, sign corrected) from the start of the task: on or off. Bare "
        "on/off are YAML 1.1 booleans; booleans and the strings are both accepted. Each task "
        "sets its own state (no carry-over).", type_="on | off"))
    switches: tuple[Switch, ...] = Field((), **_doc(
        "Timed swing-control changes inside the task, e.g. the paper's Fig. 7 switch-on.",
        type_="list of mappings"))

    def swing_control_at(self, t_task_s: float) -> bool:
        """Swing-control state at ``t_task_s`` seconds after the task started."""
        state = self.swing_control
        for switch in self.switches:
            if switch.at_s <= t_task_s:
                state = switch.swing_control
        return state


class TakeoffTask(TaskBase):
    """Climb from the floor until the load hangs at height_m (x, y: where the vehicles are)."""

    kind: Literal["takeoff"]
    height_m: Number = Field(1.0, ge=0.2, le=10, **_doc(
        "Height of the load (z) at the end; the vehicles are a cable length (times cos alpha) "
        "higher."))
    duration_s: Number = Field(6.0, ge=1, le=120, **_doc("Time for the climb."))


class HoldTask(TaskBase):
    """Keep the load at one position (pokes, free and controlled swing: Figs. 7, 10, 11)."""

    kind: Literal["hold"]
    position_m: Vec3 | None = Field(None, **_doc(
        "Load position [x, y, z], world ENU; omitted = where the previous task left it. Where "
        "that is known, position_m must equal it: move with a waypoint (the runner would "
        "otherwise insert a move that the mission's timeline does not include)."))
    duration_s: Number = Field(..., gt=0, le=3600, **_doc("How long to hold."))
    doublet_deg: Number = Field(0.0, ge=0, le=10, **_doc(
        "Roll and pitch doublets added to the attitude setpoints during the hold, amplitude "
        "(0 = none): +A then -A on roll, a 1.5 s rest, the same on pitch, repeated from 1 s "
        "into the hold until 1 s before its end. They give `offboard identify` the inner "
        "loop's response to fit; a few degrees suffice.", unit="deg"))
    doublet_s: Number = Field(0.3, ge=0.05, le=2, **_doc(
        "Length of each half of a doublet (doublet_deg).", unit="s"))


class WaypointTask(TaskBase):
    """Move the load in a straight line to to_m, then hold (Figs. 8, 12, 13)."""

    kind: Literal["waypoint"]
    to_m: Vec3 = Field(..., **_doc("Load target [x, y, z], world ENU."))
    duration_s: Number | None = Field(None, gt=0, le=600, **_doc(
        "Move time, start to arrival; give this or speed_m_s (not for a step). The peak speed, "
        "factor x distance / duration_s (minjerk 1.875, smooth 2.46, trapezoid 1.5), is "
        "checked against limits.max_speed_m_s."))
    speed_m_s: Number | None = Field(None, gt=0, le=10, **_doc(
        "Peak speed of the move; give this or duration_s (not for a step). The move time is "
        "factor x distance / speed_m_s (known before flight once the start is)."))
    profile: Literal["smooth", "minjerk", "trapezoid", "step"] = Field("smooth", **_doc(
        "smooth: 9th-order rest-to-rest, vehicle references smooth too; minjerk: quintic "
        "minimum jerk (the vehicle velocity reference steps a little at both ends); "
        "trapezoid: accelerate, cruise, brake, a third of the time each; step: the reference "
        "jumps to to_m at once (the paper's waypoint test; the task lasts hold_s)."))
    hold_s: Number = Field(0.0, ge=0, le=3600, **_doc(
        "Hold at to_m after arriving (> 0 for a step)."))


class CircleTask(TaskBase):
    """The load flies a horizontal circle (Figs. 9, 14; eqs. 18-23).

    The load must be on the circle when the task starts (checked when known; e.g. a waypoint
    to centre + (radius, 0)); with two or more vehicles at an azimuth from the centre where the
    formation is radial (formation_axis_deg + k 360 / n). It sweeps 2 pi revolutions
    counter-clockwise seen from above: the angular rate ramps 0 -> omega over spin_up_s, holds,
    and ramps back to 0 over spin_up_s. Duration = 2 pi revolutions / omega + spin_up_s.
    """

    kind: Literal["circle"]
    centre_m: Vec2 = Field(..., **_doc("Centre [x, y] of the load's circle, world ENU."))
    height_m: Number = Field(..., ge=0.2, le=10, **_doc("Height of the load (z)."))
    radius_m: Number = Field(..., gt=0, le=10, **_doc(
        "Radius of the load's circle (r). The vehicle orbit r - L sin(beta) (one vehicle; beta "
        "= atan(r omega^2 / g) is the steady cable angle) or the inner vehicle's r - L "
        "sin(alpha + beta) (two or more) must stay > 0 (checked)."))
    omega_rad_s: Number = Field(..., gt=0, le=5, **_doc(
        "Angular rate of the load around the centre (omega_0), counter-clockwise from above."))
    revolutions: Number = Field(2.0, gt=0, le=100, **_doc(
        "Turns of the load, spin-up and spin-down included; whole turns end where they began."))
    spin_up_s: Number = Field(3.0, gt=0, le=60, **_doc(
        "Linear ramp of the angular rate at the start (0 -> omega) and at the end (back to 0); "
        "must fit in the turns: omega spin_up_s <= 2 pi revolutions."))


class LandTask(TaskBase):
    """Lower the load to the floor, then land the vehicles (x, y: where the load is)."""

    kind: Literal["land"]
    duration_s: Number = Field(6.0, ge=1, le=120, **_doc(
        "Time to lower the load to the floor; touchdown and disarm follow."))


Task = Annotated[
    Union[TakeoffTask, HoldTask, WaypointTask, CircleTask, LandTask],
    Field(discriminator="kind"),
]
TASK_KINDS: dict[str, type[TaskBase]] = {
    "takeoff": TakeoffTask,
    "hold": HoldTask,
    "waypoint": WaypointTask,
    "circle": CircleTask,
    "land": LandTask,
}
