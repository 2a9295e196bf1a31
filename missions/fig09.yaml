# Paper Fig. 9: the load flies a circle of radius 1 m at 1.25 rad/s, one quadrotor.
# Steady state: cable angle atan(r omega^2 / g) = 9.0 deg, the vehicle orbits at about 0.84 m.
# Timeline (mission time): take-off 0-6, to (1, 0) 6-14, circle 14-33.1 (3 turns, 4 s ramps),
# home 33.1-40.1, land 40.1-46.1 s.
name: fig09
description: >
  One vehicle: the load tracks a 1 m circle at 1.25 rad/s with swing control on.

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
    duration_s: 6
  - kind: waypoint
    name: to-circle-start      # the circle starts at centre + (radius, 0)
    to_m: [1.0, 0, 1.0]
    duration_s: 4
    hold_s: 4
    swing_control: on
  - kind: circle
    name: circle
    centre_m: [0, 0]
    height_m: 1.0
    radius_m: 1.0
    omega_rad_s: 1.25
    revolutions: 3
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
  seed: 9
