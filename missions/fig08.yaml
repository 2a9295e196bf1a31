# Paper Fig. 8: waypoint transition (1, 1) m -> (-1, -1) m -> (1, 1) m, one quadrotor, with
# step references as in the paper; first with swing control off, then the same with it on.
# Timeline (mission time): take-off 0-6, to the start point 6-16, off: out 16-36, back 36-61
# (switch on at 56 to settle before the second run), on: out 61-76, back 76-91, home 91-97,
# land 97-103 s.
name: fig08
description: >
  One vehicle carries the load from (1, 1) to (-1, -1) and back with step references: swing
  control off (the paper: oscillation over 10 s), then on (4-5 s).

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

control:
  # A 2.8 m step with the swing free can swing the load past the default 45 deg limit; the
  # point of the run is to watch that swing, so the failure threshold is raised.
  swing_limit_deg: 60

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
    name: to-start
    to_m: [1, 1, 1.0]
    duration_s: 4
    hold_s: 6
    swing_control: on      # arrive at the start point with the load at rest
  - kind: waypoint
    name: off-out
    to_m: [-1, -1, 1.0]
    profile: step
    hold_s: 20
    swing_control: off
  - kind: waypoint
    name: off-back
    to_m: [1, 1, 1.0]
    profile: step
    hold_s: 25
    swing_control: off
    switches:
      - {at_s: 20, swing_control: on}   # settle before the controlled run
  - kind: waypoint
    name: on-out
    to_m: [-1, -1, 1.0]
    profile: step
    hold_s: 15
    swing_control: on
  - kind: waypoint
    name: on-back
    to_m: [1, 1, 1.0]
    profile: step
    hold_s: 15
    swing_control: on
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
  seed: 8
