"""What a PX4 vehicle does when its offboard setpoints stop (pure).

PX4 leaves OFFBOARD when no setpoint arrived for COM_OF_LOSS_T seconds and switches to the
mode its offboard-loss action parameter names:

- PX4 1.14 and newer: COM_OBL_RC_ACT, whatever the RC (COM_OBL_ACT no longer exists):
  0 Position, 1 Altitude, 2 Manual, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm;
- older PX4: COM_OBL_ACT without RC (-1 disabled, 0 Land, 1 Hold, 2 Return, 3 Terminate,
  4 Lockdown) and COM_OBL_RC_ACT with RC (as above, 7 Lockdown).

The application reads these from each vehicle at connect (``offboard.flight.link``) and says,
when a vehicle's link is lost, what the vehicle will do by itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Optional

__all__ = ["OffboardLossPolicy", "offboard_loss_policy", "PARAMS", "NEW_ACTION_PARAM_SINCE"]

PARAMS = ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_OBL_ACT")
NEW_ACTION_PARAM_SINCE = (1, 14)   # from this PX4 version on only COM_OBL_RC_ACT exists

_RC_ACT = {-1: "disabled", 0: "Position mode", 1: "Altitude mode", 2: "Manual mode",
           3: "Return mode", 4: "Land mode", 5: "Hold mode", 6: "Terminate (motors off)",
           7: "Disarm"}
_RC_ACT_OLD = {**_RC_ACT, 7: "Lockdown"}
_OBL_ACT = {-1: "disabled", 0: "Land mode", 1: "Hold mode", 2: "Return mode",
            3: "Terminate (motors off)", 4: "Lockdown"}
_VERB = {"Land mode": "lands", "Hold mode": "holds where it is", "Return mode": "returns",
         "Position mode": "holds position (Position mode; PX4 falls back to Land without a "
                          "position estimate)",
         "Altitude mode": "holds altitude (Altitude mode)", "Manual mode": "goes to Manual",
         "Terminate (motors off)": "stops its motors (Terminate)", "Disarm": "disarms",
         "Lockdown": "locks down its motors", "disabled": "stays in OFFBOARD (failsafe disabled)"}


@dataclass(frozen=True)
class OffboardLossPolicy:
    timeout_s: Optional[float]     # COM_OF_LOSS_T; None when not read
    action: str                    # e.g. "Land mode"; "unknown" when not read
    params: str                    # the parameters it comes from, e.g. "COM_OBL_RC_ACT=4"

    @property
    def lands(self) -> bool:
        return self.action == "Land mode"

    def describe(self) -> str:
        """One sentence: when PX4 acts and what it does."""
        when = ("PX4 leaves OFFBOARD after COM_OF_LOSS_T (not read) without setpoints"
                if self.timeout_s is None else
                f"PX4 leaves OFFBOARD {self.timeout_s:.1f} s after the last setpoint it got "
                f"(COM_OF_LOSS_T)")
        if self.action == "unknown":
            return f"{when}; its action is unknown ({self.params})"
        return f"{when} and {_VERB.get(self.action, self.action)} ({self.params})"


def offboard_loss_policy(values: Mapping[str, Optional[float]],
                         px4_version: Optional[tuple[int, int, int]] = None
                         ) -> OffboardLossPolicy:
    """The policy from the parameters read (None = not read or unknown to the vehicle).

    `px4_version` (major, minor, patch) decides which action parameter applies when both
    were read; unknown (None or 0.0.0) with COM_OBL_ACT present: an older PX4.
    """
    timeout = values.get("COM_OF_LOSS_T")
    timeout = float(timeout) if timeout is not None and math.isfinite(timeout) else None
    rc = values.get("COM_OBL_RC_ACT")
    old = values.get("COM_OBL_ACT")
    version_known = px4_version is not None and tuple(px4_version[:2]) != (0, 0)
    newer = version_known and tuple(px4_version[:2]) >= NEW_ACTION_PARAM_SINCE
    if old is not None and not newer:
        o = int(old)
        no_rc = _OBL_ACT.get(o, f"action {o}")
        text = f"COM_OBL_ACT={o}: {no_rc} without RC"
        if rc is not None:
            text += f"; with RC COM_OBL_RC_ACT={int(rc)}: {_RC_ACT_OLD.get(int(rc), int(rc))}"
        return OffboardLossPolicy(timeout, no_rc, text)
    if rc is None:
        return OffboardLossPolicy(timeout, "unknown", "COM_OBL_RC_ACT not read")
    r = int(rc)
    table = _RC_ACT if (newer or not version_known) else _RC_ACT_OLD
    action = table.get(r, f"action {r}")
    return OffboardLossPolicy(timeout, action, f"COM_OBL_RC_ACT={r}: {action}")
