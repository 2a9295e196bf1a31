"""Mission schema: the pydantic v2 models of a YAML mission, every default in ONE place.

Each field's default, range, unit and meaning is its ``Field`` (here, and for the tasks in
:mod:`offboard.mission.tasks`; value types and validators in :mod:`offboard.mission.fields`);
``python -m offboard.mission.loader --describe`` renders them into docs/missions.md, so edit
them there, not in the doc.
The swing and position gains to tune live in :class:`Gains` (search for "TUNING").

Conventions (docs/architecture.md): world frame ENU-like, z up, z = 0 the floor; SI units in the
names; degrees only for angles a person types (tilts, headings, swing). **Every position in a
task is a position of the load**, as in the paper (its waypoints and circles are load
references); the runner derives the vehicle references from the formation geometry
(:meth:`Mission.hover_offsets_m`, eqs. 19-23).

Cross-field checks (counts, names, geometry, timing, limits) run in
:func:`offboard.mission.checks._analyse` when a
:class:`Mission` is built and raise :class:`MissionError` listing every problem found, each with
its data path. :func:`offboard.mission.loader.load_mission` adds the file, line and column.
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import (
    Discriminator,
    Field,
    Tag,
    PrivateAttr,
    model_validator,
)

from offboard.mission.fields import (CableLength, Connection, Flag, GRAVITY_M_S2, Host, Integer,
                                     IpAddress, Issue, MissionError, Name, NonNegativeGain2,
                                     IntegralLimit3, NonNegativeGain3, Number, PEAK_SPEED_FACTOR,
                                     POSITION_JUMP_TOLERANCE_M, PositiveGain2, PositiveGain3, Text,
                                     Vec3, ViconName, _Model, _doc)
from offboard.mission.tasks import (CircleTask, HoldTask, LandTask, Switch, TASK_KINDS, TakeoffTask,
                                    Task, TaskBase, WaypointTask)
from offboard.mission.truth import Truth, TruthLoad, TruthVehicle
from offboard.mission.checks import TaskTiming, _analyse, _hover_offsets

__all__ = [
    "GRAVITY_M_S2",
    "POSITION_JUMP_TOLERANCE_M",
    "PEAK_SPEED_FACTOR",
    "Issue",
    "MissionError",
    "Limits",
    "Vehicle",
    "Load",
    "Gains",
    "Geofence",
    "Control",
    "Mocap",
    "NatNet",
    "Log",
    "Switch",
    "TaskBase",
    "TakeoffTask",
    "HoldTask",
    "WaypointTask",
    "CircleTask",
    "LandTask",
    "Task",
    "TASK_KINDS",
    "Disturbance",
    "SimMocap",
    "Wind",
    "Sim",
    "Truth",
    "TruthVehicle",
    "TruthLoad",
    "Mission",
    "TaskTiming",
]

# --------------------------------------------------------------------------------------------
# Vehicles and load
# --------------------------------------------------------------------------------------------


class Limits(_Model):
    """Per-vehicle limits applied by the controller and checked against the tasks."""

    tilt_max_deg: Number = Field(35.0, gt=0, le=60, **_doc(
        "Largest tilt (roll/pitch from level) the controller commands; eq. 14's clamp."))
    thrust_min: Number = Field(0.1, ge=0, lt=1, **_doc(
        "Lowest normalised thrust (0..1, PX4 style) commanded in flight."))
    thrust_max: Number = Field(0.9, gt=0, le=1, **_doc(
        "Highest normalised thrust commanded; must exceed the thrust needed to hover with the "
        "vehicle's share of the load (checked)."))
    max_speed_m_s: Number = Field(2.0, gt=0, le=10, **_doc(
        "Speed limit of the vehicle and load references; waypoint and circle speeds are "
        "checked against it."))
    max_horizontal_accel_m_s2: Number = Field(5.0, ge=0.1, le=20, **_doc(
        "Largest horizontal acceleration the outer loop commands (eq. 13 plus eq. 16, before "
        "eq. 14 adds the cable's pull and clamps the tilt), m/s^2 (PX4 bounds its setpoints "
        "with MPC_ACC_HOR_MAX; here it bounds the controller's output). "
        "With a heavy load this, not tilt_max_deg, can bound a step: one vehicle, 0.5 m "
        "cable, 0.2 kg load, the best gains of a 600-trial tune: the paper's step settles in "
        "1.55 T_pend at 5, 1.51 at 6, 1.48 at 7 (where the 35 deg tilt takes over). Three "
        "vehicles or more: also no more than 0.85 g tan(formation_half_angle_deg) cos(180 deg "
        "/ n), past which the formation's acceleration slackens a cable (2.4 m/s^2 for three "
        "at 30 deg)."))
    max_vertical_accel_m_s2: Number = Field(4.0, ge=0.1, le=8.8, **_doc(
        "Largest vertical acceleration the outer loop commands, up or down, m/s^2 (below g, so "
        "the thrust always points up)."))


class Vehicle(_Model):
    """One quadrotor."""

    name: Name = Field(..., **_doc(
        "Vehicle name for logs, plots and sim.disturbances[].body; letters, digits, _ or -; "
        "unique; not 'load'."))
    mocap_body: ViconName = Field(..., **_doc(
        "Vicon Tracker object name of this vehicle (1..24 bytes, as in the UDP Object Stream), "
        "or its Motive rigid body's streaming name (mocap.source natnet); unique among "
        "vehicles and the load."))
    connection: Connection = Field(..., **_doc(
        "MAVSDK connection URL, one per vehicle: udpin://0.0.0.0:14540 (PX4 SITL instance i "
        "talks to 14540+i), udpout://HOST:PORT, tcpin://HOST:PORT, tcpout://HOST:PORT, "
        "serial:///dev/ttyUSB0:57600. udpin://:P is rejected (as MAVSDK does), udp:// too."))
    mass_kg: Number = Field(..., ge=0.05, le=20, **_doc(
        "Ready-to-fly mass without the load (m_Q; the paper's FPV250: 0.5)."))
    hover_thrust: Number = Field(..., ge=0.05, le=0.95, **_doc(
        "Normalised thrust that hovers the vehicle without the load: PX4 MPC_THR_HOVER."))
    limits: Limits = Field(default_factory=Limits, **_doc("Controller limits.", type_="mapping"))
    attitude_time_constant_s: Number = Field(0.125, ge=0.04, le=1.0, **_doc(
        "Time constant of the inner loop's roll and pitch response to an attitude setpoint "
        "(the mean delay of its step response: about the time to 63 %); `offboard identify` "
        "measures it. `gains: auto` designs for it; the simulators fly it unless sim.truth "
        "says otherwise. Default 0.125: PX4's MC_ROLL_P / MC_PITCH_P 8 (1 / 8 s).",
        unit="s", range_="0.04..1"))
    yaw_deg: Number | None = Field(None, ge=-360, le=360, **_doc(
        "Heading to hold, degrees counter-clockwise from world +x (ENU); omitted = the heading "
        "the vehicle has when the mission starts."))


class Load(_Model):
    """The cable-suspended point-mass load."""

    mocap_body: ViconName = Field(..., **_doc(
        "Vicon Tracker object name (or Motive rigid body name) of the load."))
    mass_kg: Number = Field(..., gt=0, le=20, **_doc(
        "Load mass (m_L; the paper's: 0.022). Checked against every vehicle's thrust_max."))
    cable_lengths_m: tuple[CableLength, ...] = Field(..., min_length=1, max_length=8, **_doc(
        "Cable length L per vehicle, in the order of vehicles (one entry each).",
        type_="list of numbers", range_="each 0.2 <= x <= 5"))
    formation_half_angle_deg: Number = Field(30.0, gt=0, le=60, **_doc(
        "Two or more vehicles: angle of each cable from the vertical at hover (alpha, half the "
        "angle between two cables). Not allowed with one vehicle (its cable hangs vertically)."))
    formation_axis_deg: Number = Field(0.0, ge=-360, le=360, **_doc(
        "Two or more vehicles: azimuth of vehicles[0] seen from the load, degrees "
        "counter-clockwise from world +x; vehicles[i] sits at formation_axis_deg + 360 i / n. "
        "With two vehicles: the direction from vehicles[1] to vehicles[0]. In a circle the "
        "cables lie in the radial plane instead, vehicles[0] outside (eqs. 21-23)."))


class Gains(_Model):
    """Outer-loop gains, shared by all vehicles.

    TUNING: these defaults are the one place the controller's gains come from (paper hardware:
    m_Q 0.5 kg, L 1 m, 50 Hz). The four horizontal gains are one full-state feedback on
    (vehicle error, its rate, swing, its rate) and were searched together: on a reduced model
    of the lockstep sim (vehicle acceleration = the command through 20 ms dead time and a
    18 rad/s, zeta 0.85 second-order lag, fitted to the PX4-like inner loop; 50 Hz hold;
    pendulum with the load's drag; the 5 m/s^2 limit), then in the lockstep sim, for the
    15 deg poke and the 2.83 m step reference with swing control on, one and two vehicles:
    swing below 1 deg for good within 2 s, also at 0.7 deg (margin), and no worse than about
    3 s under plant changes (inner loop 30 % slower, 15 ms more delay, load drag x0.5 / x2,
    load mass x0.5 / x1.5). Measured in the lockstep sim (1 mm mocap noise, one / two
    vehicles): poke 1.45 s / 1.40 s, step 1.86-1.87 s / 1.74 s, free swing after a poke
    13.7 s / 15.6 s, circles 3.0 cm / 2.2 cm RMS (tests/test_sim_performance.py).
    What it costs: the horizontal position loop is soft and well damped (omega_n 1.26 rad/s,
    zeta 1.46), so after a 2.8 m step the load is within 30 cm of the goal after 4.8-5.2 s
    and within 10 cm after 6.6-7.6 s. The swing is quiet because the approach is gentle: a
    load decelerating at 0.17 m/s^2 already hangs 1 deg off. Stiffer sets (kp 3-4) arrive in
    3-4 s but leave a swing that needs 2.4-2.7 s to die below 1 deg; sets that settle faster
    than about 1.8 s do it by parking the swing just under 1 deg and fall apart with the
    plant changes above. With the plant changes this set needs up to 2.7 s (slower inner
    loop) and 3.0 s (half the load drag) on the one-vehicle step. kp_load 7 stiffens the
    pendulum (sqrt(g/L + kp_load) = 4.1 rad/s); with kd_load 0.95 and the vehicle's lag it
    damps the coupled modes (more kd_load is slower). The integrator runs only within 0.3 m
    of the reference (control.PositionPidGains.integral_zone_m), so the step does not wind
    it up.
    """

    kp: PositiveGain3 = Field((1.6, 1.6, 3.0), **_doc(
        "Position P gain K_po of eq. 13, per axis [x, y, z] or one number for all.",
        unit="1/s^2", type_="number or [x, y, z]", range_="0 < x <= 20"))
    ki: NonNegativeGain3 = Field((0.3, 0.3, 1.2), **_doc(
        "Position I gain K_io of eq. 13 (0 disables the integral). z 1.2 (was 0.4): it trims "
        "each vehicle's hover thrust, and two vehicles whose hover thrusts are off by +0.05 "
        "and -0.05 fly at different heights until it has, which moves the load towards the "
        "higher one (fig13 in the lockstep sim: the load up to 0.72 m off its reference "
        "after take-off with 0.4, 0.10 m with 1.2; the declared rig's figures unchanged).",
        unit="1/s^3", type_="number or [x, y, z]", range_="0 <= x <= 10"))
    kd: PositiveGain3 = Field((3.7, 3.7, 2.5), **_doc(
        "Position D gain K_do of eq. 13.", unit="1/s", type_="number or [x, y, z]",
        range_="0 < x <= 20"))
    integral_limit_m_s2: IntegralLimit3 = Field((1.0, 1.0, 3.0), **_doc(
        "Anti-windup: clamp on each axis of the integral term's acceleration, K_io * integral. "
        "z 3 (was 1, as x and y): the z integral trims the hover thrust, and a true hover "
        "thrust h where 0.5 is declared needs g |h / 0.5 - 1| of it, 1.96 m/s^2 at 0.1 off; "
        "with 1 fig12 and fig13 failed at +-0.1 (slack at their first step, the geofence), "
        "with 3 every shipped mission flies at +-0.05 and +-0.1. 3 trims h from 0.35 to 0.65.",
        unit="m/s^2", type_="number or [x, y, z]", range_="0 < x <= 10"))
    kp_load: NonNegativeGain2 = Field((7.0, 7.0), **_doc(
        "Swing P gain K_pL on rho - rho_des (horizontal, [x, y] or one number). Sign as derived "
        "by the project (eq. 16 corrected): a_L = +K_pL (rho - rho_des) + K_dL (rho' - rho'_des), "
        "rho = load minus vehicle; positive gains DAMP the swing (the vehicle accelerates with "
        "the load's motion relative to it). Eq. 16 as printed has the opposite sign and pumps "
        "energy into the swing.", unit="1/s^2", type_="number or [x, y]", range_="0 <= x <= 20"))
    kd_load: PositiveGain2 = Field((0.95, 0.95), **_doc(
        "Swing D gain K_dL on rho' - rho'_des; positive damps (same sign convention as "
        "kp_load). With the vehicle following exactly it adds K_dL to the pendulum's "
        "2 zeta omega_n; with the vehicle's lag more is not faster.",
        unit="1/s", type_="number or [x, y]", range_="0 < x <= 20"))
    cable_pull_feedback: Number = Field(0.0, ge=0, le=1, **_doc(
        "How much of eq. 14's compensation of the cable's pull on the vehicle comes from the "
        "cable as measured instead of as desired (rho instead of rho_des): 0 as desired, 1 as "
        "measured, so a swinging load does not drag the vehicle about. For heavy loads: one "
        "vehicle, L 0.5 m, 0.2 kg on 0.5 kg, the shipped gains settle a 15 deg poke in "
        "0.86 T_pend with 1 against 1.79 with 0 (lockstep sim); on 2 m cables it is slower "
        "(0.94 against 0.60), so `offboard tune` searches it. Only with swing control on and "
        "the cable taut.", unit="-", range_="0..1"))
    load_offset_adapt_s: Number = Field(3.0, ge=0, le=30, **_doc(
        "Time constant of the load-offset estimate; 0 switches it off. While the load rests at "
        "a resting reference, the steady offset of the cable from rho_des (cables not quite "
        "the declared length, a steady wind at a hold) is learnt over this time and both "
        "references move by it, so the load hangs on its goal and eq. 16 does not push "
        "against an offset that is not a swing. Two vehicles, cables 4 % long and 4 % short "
        "at L 1 m: the load 9 cm off 20 s after a step without it, 0.7 cm with 3 s; 5 % short "
        "and long at 1.4 m: 0.7 m off for the whole mission without it (eq. 16 holds the "
        "vehicles half a metre off their references), under 4 cm with it. Learnt only "
        "while the vehicle is nearly still (under 0.1 m/s), so a swing being damped does not "
        "feed it.",
        unit="s", range_="0..30"))


# --------------------------------------------------------------------------------------------
# Control and mocap
# --------------------------------------------------------------------------------------------


class Geofence(_Model):
    """An axis-aligned box in the world frame (ENU, z up, z = 0 the floor)."""

    min_m: Vec3 = Field((-2.5, -2.5, -0.3), **_doc(
        "Lower corner [x, y, z]. z slightly below 0 tolerates mocap noise on the floor."))
    max_m: Vec3 = Field((2.5, 2.5, 3.0), **_doc("Upper corner [x, y, z]; above min_m."))


class Control(_Model):
    """Outer loop, failsafes and mission-failure criteria."""

    rate_hz: Number = Field(50.0, ge=10, le=500, **_doc(
        "Outer-loop rate (the paper: 50 Hz, the mocap rate)."))
    watchdog_margin_s: Number = Field(0.2, gt=0, lt=1.0, **_doc(
        "The runner's watchdog fires when no setpoint went out for 1/rate_hz + this: MAVSDK "
        "resends the last setpoint from its own thread, so PX4's offboard-loss failsafe "
        "(COM_OF_LOSS_T, 1 s) never fires by itself. Keep it below COM_OF_LOSS_T."))
    link_lost_after_s: Number = Field(2.0, ge=0.3, le=30, **_doc(
        "A vehicle from which nothing arrives (no heartbeat, no telemetry of any kind) for "
        "this long has lost its link: the flight says so at once, sends it no more setpoints "
        "(PX4's own offboard-loss failsafe takes it COM_OF_LOSS_T after the last one, with the "
        "COM_OBL_RC_ACT action read at connect), the other vehicles hold, then land together, "
        "and the flight ends aborted (exit 4). PX4 sends a heartbeat a second and telemetry "
        "at tens of Hz; MAVSDK itself gives up after 3 s. Too short takes a busy machine's "
        "stall or one lost heartbeat on a slow radio for a dead link.",
        unit="s", range_="0.3..30"))
    feedforward_lead_s: Number = Field(0.1, ge=0, le=0.3, **_doc(
        "How far ahead along the reference the acceleration feed-forward is taken. The "
        "attitude loop, motor lag, mocap and the control period make the vehicle produce an "
        "acceleration about 0.1 s after it is asked; on a 1 m circle at 1.25 rad/s this lead "
        "takes the load's RMS error from 9 cm to 3 cm in simulation. 0 disables it.",
        unit="s", range_="0..0.3"))
    geofence: Geofence = Field(default_factory=Geofence, **_doc(
        "Box every vehicle and the load must stay in; every task's positions are checked "
        "against it (vehicles at their formation offsets).", type_="mapping"))
    swing_limit_deg: Number = Field(45.0, gt=0, le=80, **_doc(
        "The mission fails if a cable swings farther than this from its reference direction "
        "(the vertical at hover for one vehicle). `offboard sim` checks the true state; "
        "`offboard fly` the mocap estimate while the load hangs, and switches swing control "
        "on if it is off (outside a failsafe), the mission going on."))
    allow_slack_in_flight: Flag = Field(False, **_doc(
        "false: a slack cable while airborne fails the mission (the swing law assumes taut "
        "cables), outside the take-off, where the cables come taut one by one as the load is "
        "picked up (reported there, not failed); true: tolerate it (aggressive steps)."))
    slack_fail_after_s: Number = Field(0.2, gt=0, le=10, **_doc(
        "A cable slack in flight fails the mission (allow_slack_in_flight false) only once it "
        "stays slack this long: a short bump (a three-vehicle rig, a gust) is reported as a "
        "slack event with its duration, not a failure. In the lockstep sim, two vehicles or "
        "more, a slack that starts within a pendulum period (1 s at least) after a poke "
        "counts from the end of that window (a poke bounces the load on a formation's taut "
        "cables whatever the gains). "
        "Measured at the control rate.",
        unit="s", range_="0 < x <= 10"))


class NatNet(_Model):
    """OptiTrack Motive's NatNet streaming settings (mocap.source: natnet)."""

    server: Host = Field("127.0.0.1", **_doc(
        "Address of the machine running Motive (its command port answers the handshake and "
        "the model-definition requests)."))
    command_port: Integer = Field(1510, ge=1, le=65535, **_doc(
        "Motive's command port (Motive's default 1510)."))
    data_port: Integer = Field(1511, ge=1, le=65535, **_doc(
        "Motive's data port, where multicast frames arrive (Motive's default 1511)."))
    multicast: Flag = Field(True, **_doc(
        "true: frames come to multicast_group (Motive's default); false: unicast, frames come "
        "to the receiver's command socket (Motive's streaming type must match).",
        type_="true | false"))
    multicast_group: IpAddress = Field("239.255.42.99", **_doc(
        "Multicast group of the frames (Motive's default 239.255.42.99); joined on mocap.host "
        "(0.0.0.0: on the interface that routes to the server).",
        type_="IPv4 multicast address"))


class Mocap(_Model):
    """Motion-capture input."""

    source: Literal["vicon", "natnet"] = Field("vicon", **_doc(
        "vicon: Vicon Tracker UDP Object Stream on mocap.port; natnet: OptiTrack Motive's "
        "NatNet stream (mocap.natnet), rigid bodies named by the mocap_body names.",
        type_="vicon | natnet"))
    host: Host = Field("0.0.0.0", **_doc(
        "Local address the receiver binds (Tracker pushes the stream to this machine); "
        "0.0.0.0 = every interface. NatNet: also the interface the multicast group is joined "
        "on."))
    port: Integer = Field(51001, ge=1, le=65535, **_doc(
        "UDP port of the Vicon stream (Tracker's default 51001); NatNet uses mocap.natnet's "
        "ports."))
    up_axis: Literal["y", "z"] | None = Field(None, **_doc(
        "Which world axis the stream has up: Motive streams y up unless its streaming setting "
        "says z; either is mapped into the project's world (z up). Omitted = y for natnet, z "
        "for vicon (Vicon's world is z up; y is refused).", type_="y | z"))
    natnet: NatNet = Field(default_factory=NatNet, **_doc(
        "NatNet server and ports (source natnet only).", type_="mapping"))
    rate_hz: Number = Field(50.0, ge=1, le=1000, **_doc(
        "Frame rate Tracker or Motive streams at (the paper: 50 Hz)."))
    latency_s: Number | None = Field(None, ge=0, le=0.5, **_doc(
        "Delay from a pose to the ground station (Tracker or Motive plus the network), s: "
        "what `gains: auto` designs for. Omitted = sim.mocap.latency_s (the simulated "
        "stream's). The tuner's draws add up to 20 ms to the simulated one, not to this.",
        unit="s", range_="0..0.5"))
    stale_after_s: Number = Field(0.1, ge=0.02, le=2, **_doc(
        "A body not seen for this long is stale and the runner's failsafe acts; must exceed "
        "one frame, 1/rate_hz."))
    allowed_sources: tuple[IpAddress, ...] = Field((), **_doc(
        "Only datagrams from these IP addresses (any port) are used, from the start. Empty: "
        "the first sender whose frames carry the mission's bodies is pinned (address and "
        "port) before arming and every other sender's datagrams are dropped, counted and "
        "reported; two senders streaming the bodies at start: `offboard fly` does not arm "
        "and exits 3, naming both (list the right one here). Vicon and NatNet frames alike.",
        type_="list of IP addresses"))

    @property
    def stream_up_axis(self) -> str:
        """up_axis with its default filled in ("y" for natnet, "z" for vicon)."""
        if self.up_axis is not None:
            return self.up_axis
        return "y" if self.source == "natnet" else "z"


class Log(_Model):
    """The flight log's file (`offboard fly MISSION --log FILE`, `offboard sim MISSION --log FILE`)."""

    scene_rate_hz: Number = Field(5.0, ge=0, le=50, **_doc(
        "How often, per second of mission time, the log file gets the 3D scene (what moves: "
        "the references and the cables; the vehicles and the load are drawn once and move "
        "with /tf), /tf and the plot series (/swing, /tension, /setpoint, /health, "
        "/control); 0: none of them in the file. /tick, /event and the plant's /truth are "
        "logged every tick whatever this says, and the live view (--live) draws at 25 Hz. "
        "Two vehicles (offboard fly --sitl, a hold with pokes: benchmarks/bench_soak.py): the "
        "flight log grows about 25 MB an hour with 5 (143 MB before the scene cost what it "
        "shows), re-logged at other rates about 20 with 0 (the ticks alone) and 32 with 10.",
        unit="Hz", range_="0..50"))


# --------------------------------------------------------------------------------------------
# Simulator-only settings
# --------------------------------------------------------------------------------------------


class Disturbance(_Model):
    """A poke: an impulse on a body at a mission time (the paper's wooden stick)."""

    at_s: Number = Field(..., ge=0, **_doc(
        "Mission time (from the start of the first task); before the mission ends."))
    body: Text = Field(..., **_doc("'load' or a vehicle name."))
    impulse_n_s: Vec3 | None = Field(None, **_doc(
        "Impulse [x, y, z], world ENU; give this or swing_deg."))
    swing_deg: Number | None = Field(None, gt=0, le=60, **_doc(
        "Load only: poke hard enough to start a swing of this amplitude (the simulator converts "
        "it to an impulse); 15 is about the paper's stick. Below control.swing_limit_deg."))
    direction_deg: Number = Field(0.0, ge=-360, le=360, **_doc(
        "With swing_deg: horizontal direction of the poke, degrees counter-clockwise from "
        "world +x. Two vehicles: 90 from formation_axis_deg is the free pendulum mode."))


class SimMocap(_Model):
    """Simulated motion capture."""

    noise_m: Number = Field(0.001, ge=0, le=0.05, **_doc(
        "Standard deviation of the position noise per axis."))
    latency_s: Number = Field(0.01, ge=0, le=0.5, **_doc(
        "Delay from the true pose to the sample (Tracker plus network: a few ms to ~10 ms)."))
    dropout: Number = Field(0.0, ge=0, le=0.5, **_doc(
        "Fraction of frames lost, at random.", unit="fraction"))
    rate_hz: Number | None = Field(None, ge=1, le=1000, **_doc(
        "Frame rate of the simulated stream; omitted = mocap.rate_hz."))


class Wind(_Model):
    """Simulated wind on the vehicles and the load."""

    steady_m_s: Vec3 = Field((0.0, 0.0, 0.0), **_doc("Steady wind velocity [x, y, z]."))
    gust_m_s: Number = Field(0.0, ge=0, le=20, **_doc(
        "Amplitude of a sinusoidal gust along the steady wind's direction (+x without one)."))
    gust_period_s: Number = Field(5.0, gt=0, le=600, **_doc("Period of the gust."))


class Sim(_Model):
    """Only the simulator reads this section; real flights ignore it."""

    seed: Integer = Field(0, ge=0, le=2**32 - 1, **_doc(
        "Random seed (mocap noise, dropout).", unit="-"))
    start: Literal["on_ground", "hovering"] = Field("on_ground", **_doc(
        "on_ground: vehicles and load rest on the floor (the first task is a takeoff); "
        "hovering: the load hangs at rest at start_position_m (no takeoff; sim only)."))
    start_position_m: Vec3 | None = Field(None, **_doc(
        "Load position at the start: required for hovering; on_ground: z = 0, omitted = "
        "[0, 0, 0]."))
    initial_swing_deg: Number = Field(0.0, ge=0, le=60, **_doc(
        "Hovering only: initial swing of the load along +x."))
    disturbances: tuple[Disturbance, ...] = Field((), **_doc(
        "Pokes at mission times.", type_="list of mappings"))
    mocap: SimMocap = Field(default_factory=SimMocap, **_doc(
        "Simulated mocap.", type_="mapping"))
    wind: Wind = Field(default_factory=Wind, **_doc("Simulated wind.", type_="mapping"))
    truth: Truth = Field(default_factory=Truth, **_doc(
        "The rig as it really is where it differs from the mission (masses, hover thrust, "
        "inner loop, motors, cables, load drag): the simulators fly it, the controller sees "
        "the declared values.", type_="mapping"))


# --------------------------------------------------------------------------------------------
# Mission
# --------------------------------------------------------------------------------------------


def _gains_branch(value) -> str:
    """Which of `gains:`'s forms to validate (one only, so an error names one): a mapping, or
    anything else against "auto"."""
    return "mapping" if isinstance(value, (dict, Gains)) else "gains"


# "gains" as the tag of the literal: the loader drops a tag that is not a key of the data, and
# the literal's error then sits on `gains` itself
GainsOrAuto = Annotated[Union[Annotated[Gains, Tag("mapping")],
                              Annotated[Literal["auto"], Tag("gains")]],
                        Discriminator(_gains_branch)]


class Mission(_Model):
    """A validated mission: frozen, defaults filled, cross-checked."""

    name: Text = Field(..., min_length=1, max_length=80, **_doc("Mission name."))
    description: Text = Field("", max_length=4000, **_doc("Free text: what the mission shows."))
    vehicles: tuple[Vehicle, ...] = Field(..., min_length=1, max_length=8, **_doc(
        "The quadrotors (1..8); their order is the order of load.cable_lengths_m.",
        type_="list of mappings"))
    load: Load = Field(..., **_doc("The suspended load.", type_="mapping"))
    gains: GainsOrAuto = Field("auto", **_doc(
        "Outer-loop gains: `auto` (also when omitted) designs eq. 13/16's horizontal gains "
        "from the declared rig (vehicles, load, cables, formation, limits, control rate, "
        "sim.mocap.latency_s, attitude_time_constant_s; docs/tuning.md), z stiffer than the "
        "defaults below (kp 5, kd 3.5, ki 3: a hover thrust off by 0.05 trimmed in about 1 s), "
        "the rest as the defaults below; a mapping gives them (what it omits: the defaults below, the paper's "
        "rig's). `offboard gains MISSION` prints both.", type_="auto | mapping"))
    control: Control = Field(default_factory=Control, **_doc(
        "Loop rate, failsafes, failure criteria.", type_="mapping"))
    mocap: Mocap = Field(default_factory=Mocap, **_doc("Motion capture.", type_="mapping"))
    tasks: tuple[Task, ...] = Field(..., min_length=1, max_length=1000, **_doc(
        "What to fly, in order; each task has a kind.", type_="list of mappings"))
    log: Log = Field(default_factory=Log, **_doc("The flight log's file.", type_="mapping"))
    sim: Sim = Field(default_factory=Sim, **_doc("Simulator only.", type_="mapping"))

    _timeline: tuple[TaskTiming, ...] = PrivateAttr(default=())
    _gains_auto: bool = PrivateAttr(default=False)

    @model_validator(mode="after")
    def _cross_check(self) -> "Mission":
        if isinstance(self.gains, str):          # "auto": designed from the declared rig
            from offboard.mission.auto_gains import designed_gains

            try:
                designed = designed_gains(self, Gains)
            except (ValueError, ArithmeticError, IndexError, ZeroDivisionError):
                designed = Gains()               # the cross-checks below say what is wrong
            object.__setattr__(self, "gains", designed)
            self._gains_auto = True
        timeline, problems = _analyse(self)
        if problems:
            raise MissionError([Issue(loc, message) for loc, message in problems])
        self._timeline = timeline
        return self

    @property
    def gains_auto(self) -> bool:
        """True when the gains were designed from the rig (`gains: auto` or none named)."""
        return self._gains_auto

    @property
    def vehicle_names(self) -> tuple[str, ...]:
        """Vehicle names in mission order."""
        return tuple(v.name for v in self.vehicles)

    @property
    def timeline(self) -> tuple[TaskTiming, ...]:
        """Per task: start time, duration and load positions, where known before flight."""
        return self._timeline

    @property
    def task_durations_s(self) -> tuple[float | None, ...]:
        """Duration of each task in seconds (None: depends on the flight)."""
        return tuple(t.duration_s for t in self._timeline)

    @property
    def task_start_times_s(self) -> tuple[float | None, ...]:
        """Mission time at which each task starts (None after an unknown duration)."""
        return tuple(t.start_s for t in self._timeline)

    @property
    def duration_s(self) -> float | None:
        """Total mission time, or None if any task's duration is unknown."""
        durations = self.task_durations_s
        return None if any(d is None for d in durations) else float(sum(durations))

    def hover_offsets_m(self) -> tuple[tuple[float, float, float], ...]:
        """Vehicle position minus load position at hover, per vehicle (world ENU, metres).

        One vehicle: straight above, (0, 0, L). n >= 2: vehicles[i] at azimuth
        formation_axis_deg + 360 i / n, cable at formation_half_angle_deg from the vertical.
        """
        return _hover_offsets(self)
