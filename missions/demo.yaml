# Demo, about 60 s, one quadrotor: a poke with the swing free, swing control switched on while
# the load still swings, a waypoint, a circle (the paper's Fig. 9 rate), home and land.
# Timeline (mission time): take-off 0-5, hold 5-25 (poke at 8 s, switch on at 17 s), to (1, 0)
# 25-31, circle 31-49.1, home 49.1-55.1, land 55.1-60.1 s.
name: demo
description: >
  One vehicle: take-off, a poke with swing control off, switch on, waypoint, a 1 m circle at
  1.25 rad/s, land.

vehicles:
  - name: q1
    mocap_body: quad1
    connection: udpin://0.0.0.0:14540
    mass_kg: 0.5
    hover_thrust: 0.5

load:
  mocap_body: load
  mass_kg: 0.022
  cable_lengths_m: [1.0]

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
    duration_s: 5
  - kind: hold
    name: poke
    position_m: [0, 0, 1.0]
    duration_s: 20
    swing_control: off
    switches:
      - {at_s: 12, swing_control: on}   # 9 s of free swing first, then watch it damp
  - kind: waypoint
    name: to-circle-start
    to_m: [1.0, 0, 1.0]
    duration_s: 4
    hold_s: 2
    swing_control: on
  - kind: circle
    name: circle
    centre_m: [0, 0]
    height_m: 1.0
    radius_m: 1.0
    omega_rad_s: 1.25
    revolutions: 3
    spin_up_s: 3
    swing_control: on
  - kind: waypoint
    name: home
    to_m: [0, 0, 1.0]
    duration_s: 4
    hold_s: 2
    swing_control: on
  - kind: land
    duration_s: 5
    swing_control: on

sim:
  seed: 1
  disturbances:
    - {at_s: 8, body: load, swing_deg: 15, direction_deg: 0}
