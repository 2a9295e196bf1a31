"""PX4's thrust curve: the app's normalised thrust -> the collective thrust command PX4 wants
(pure).

The controller (:mod:`offboard.core.control`) thinks in a linear thrust: ``t = F / F_max`` with
``F_max = m g / hover_thrust``, so ``t = hover_thrust`` hovers. PX4 passes the commanded
collective thrust ``c`` to its mixer, which solves ``THR_MDL_FAC u^2 + (1 - THR_MDL_FAC) u = c``
for the motor output ``u`` (with THR_MDL_FAC 0, ``u = c``). The rotor's force is taken as
quadratic in ``u`` (``CT u^2``: a fixed-pitch propeller, and the rotor model of PX4's SITL
airframes), so the force is ``CT u(c)^2``: quadratic in the command when THR_MDL_FAC is 0
(measured in SITL: the iris hovered at 0.752 = sqrt(m g / 4 CT), not at MPC_THR_HOVER 0.5),
linear when it is 1.

Decision: the mission's hover_thrust stays what the app commands at hover (the command, as
PX4's MPC_THR_HOVER is), and a linear thrust ``t`` is sent as the command whose force is
``t / hover_thrust`` times the hover force: ``u = u_h sqrt(t / h)``, ``c = f u^2 + (1 - f) u``
with ``u_h`` the output at ``c = h``. So hover is unchanged whatever f, and thrust steps have
the force the controller asked for. With THR_MDL_FAC 1 (the built-in plant's linear thrust,
which its parameter table reports) the map is the identity. A lab whose motors are not
quadratic has a residual error the z integrator trims, as it trims a wrong hover_thrust.
"""

from __future__ import annotations

import math

__all__ = ["px4_thrust_command", "output_of_command"]


def output_of_command(command: float, thr_mdl_fac: float) -> float:
    """The motor output u in [0, 1] PX4's mixer gives for collective command c in [0, 1]."""
    f = min(max(float(thr_mdl_fac), 0.0), 1.0)
    c = min(max(float(command), 0.0), 1.0)
    if f < 1e-9:
        return c
    b = 1.0 - f
    return (-b + math.sqrt(b * b + 4.0 * f * c)) / (2.0 * f)


def px4_thrust_command(linear_thrust: float, hover_thrust: float, thr_mdl_fac: float) -> float:
    """The PX4 collective thrust command (0..1) whose rotor force is ``linear_thrust /
    hover_thrust`` times the force at hover (hover_thrust in (0, 1), thr_mdl_fac in [0, 1]).
    ``linear_thrust`` <= 0 gives 0; the result never exceeds 1."""
    t, h = float(linear_thrust), float(hover_thrust)
    if not (math.isfinite(t) and 0.0 < h < 1.0 and math.isfinite(thr_mdl_fac)):
        raise ValueError(f"bad thrust mapping input: thrust {t!r}, hover {h!r}, "
                         f"THR_MDL_FAC {thr_mdl_fac!r}")
    if t <= 0.0:
        return 0.0
    f = min(max(float(thr_mdl_fac), 0.0), 1.0)
    u = output_of_command(h, f) * math.sqrt(t / h)
    return min(f * u * u + (1.0 - f) * u, 1.0)
