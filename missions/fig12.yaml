# Paper Fig. 12: waypoint transition with free swing, two quadrotors.
# Timeline (mission time): take-off 0-6, to (1, 1) 6-16, step to (-1, -1) 16-36, step back
# 36-56 (swing control off for both steps), home 56-62, land 62-68 s.
name: fig12
description: >
  Two vehicles carry the load from (1, 1) to (-1, -1) and back with step references and swing
  control off (the paper: more than 15 s to subside).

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

control:
  # A 2.8 m step with the swing free can swing the load past the default 45 deg limit.
  swing_limit_deg: 60

# the paper rig's gains (the schema's defaults), as the paper's figures are flown;
# `gains: auto`, or no `gains:` at all, designs them from the rig (docs/tuning.md)
gains: {}
tasks:
  - kind: takeoff
    height_m: 1.0
    duration_s: 6
  - kind: waypoint
    name: to-start
    to_m: [1, 1, 1.0]
    duration_s: 4
    hold_s: 6
    swing_control: on      # arrive at the start point with the load at rest
  - kind: waypoint
    name: out
    to_m: [-1, -1, 1.0]
    profile: step
    hold_s: 20
    swing_control: off
  - kind: waypoint
    name: back
    to_m: [1, 1, 1.0]
    profile: step
    hold_s: 20
    swing_control: off
  - kind: waypoint
    name: home
    to_m: [0, 0, 1.0]
    duration_s: 4
    hold_s: 2
    swing_control: on
  - kind: land
    duration_s: 6
    swing_control: on

sim:
  seed: 12
