# Paper Fig. 14: cooperative trajectory tracking, two quadrotors, the load on a 1 m circle at
# 0.75 rad/s. Steady state (eqs. 21-23 with alpha = 30 deg): beta = atan(r omega^2 / g) = 3.3
# deg, q1 outside at r + L sin(alpha - beta) = 1.45 m, q2 inside at r - L sin(alpha + beta) =
# 0.45 m, equal tensions. The formation axis (0 deg) is radial at the circle's start (1, 0).
# Timeline (mission time): take-off 0-6, to (1, 0) 6-14, circle 14-34.8 (2 turns, 4 s ramps),
# home 34.8-41.8, land 41.8-47.8 s.
name: fig14
description: >
  Two vehicles: the load tracks a 1 m circle at 0.75 rad/s with swing control on; the load is
  shared equally.

vehicles:
  - name: q1
    mocap_body: quad1
    connection: udpin://0.0.0.0:14540     # PX4 SITL instance 0
    mass_kg: 0.5
    hover_thrust: 0.5
  - name: q2
    mocap_body: quad2
    connection: udpin://0.0.0.0:14541     # PX4 SITL instance 1
    mass_kg: 0.5
    hover_thrust: 0.5

load:
  mocap_body: load
  mass_kg: 0.022
  cable_lengths_m: [1.0, 1.0]
  formation_half_angle_deg: 30   # each cable 30 deg from the vertical: vehicles 1 m apart
  formation_axis_deg: 0          # q1 on the +x side of the load, q2 on the -x side

mocap:
  source: vicon
  host: 0.0.0.0
  port: 51001

# the paper rig's gains (the schema's defaults), as the paper's figures are flown;
# `gains: auto`, or no `gains:` at all, designs them from the rig (docs/tuning.md)
gains: {}
tasks:
  - kind: takeoff
    height_m: 1.0
    duration_s: 6
  - kind: waypoint
    name: to-circle-start
    to_m: [1.0, 0, 1.0]
    duration_s: 4
    hold_s: 4
    swing_control: on
  - kind: circle
    name: circle
    centre_m: [0, 0]
    height_m: 1.0
    radius_m: 1.0
    omega_rad_s: 0.75
    revolutions: 2
    spin_up_s: 4
    swing_control: on
  - kind: waypoint
    name: home
    to_m: [0, 0, 1.0]
    duration_s: 4
    hold_s: 3
    swing_control: on
  - kind: land
    duration_s: 6
    swing_control: on

sim:
  seed: 14
