# Paper Fig. 10: free swing of the load carried by two quadrotors (swing control off).
# Timeline (mission time): take-off 0-6, hold 6-56 with pokes at 11, 26, 41 s, land 56-62 s.
name: fig10
description: >
  Two vehicles hold the load at (0, 0, 1.0) m with swing control off; three pokes (the paper:
  10-15 s to die out).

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
    height_m: 1.0          # the load's height; the vehicles end at 1.87 m
    duration_s: 6
  - kind: hold
    name: pokes
    position_m: [0, 0, 1.0]
    duration_s: 50
    swing_control: off
  - kind: land
    duration_s: 6
    swing_control: off

sim:
  seed: 10
  # Pokes across the formation axis (direction 90 deg): with both cables taut the load can only
  # swing out of the plane of the cables. 15 s apart: the free swing takes 10-15 s to die out.
  disturbances:
    - {at_s: 11, body: load, swing_deg: 15, direction_deg: 90}
    - {at_s: 26, body: load, swing_deg: 15, direction_deg: 90}
    - {at_s: 41, body: load, swing_deg: 15, direction_deg: 90}
