# Paper Fig. 7: free and controlled swing of the load, one quadrotor.
# Timeline (mission time): take-off 0-6 s, hold 6-76 s, land 76-82 s.
# Pokes (sim only; by hand with a stick in the lab) at 11, 21, 31 s with swing control off,
# the switch to on at 41 s, then pokes at 46, 56, 66 s. 10 s between pokes lets each swing run
# free (the paper: more than 8 s to die out off, 4-5 s on).
name: fig07
description: >
  One vehicle holds the load at (0, 0, 1.0) m. Three pokes with swing control off, then swing
  control on (a timed switch) and three more pokes.

vehicles:
  - name: q1
    mocap_body: quad1
    connection: udpin://0.0.0.0:14540     # PX4 SITL instance 0
    mass_kg: 0.5                          # FPV250, PixHawk, 3S 1400 mAh
    hover_thrust: 0.5                     # MPC_THR_HOVER without the load: measure yours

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
    height_m: 1.0          # the load's height; the vehicle ends at 2.0 m
    duration_s: 6
  - kind: hold
    name: pokes
    position_m: [0, 0, 1.0]
    duration_s: 70
    swing_control: off
    switches:
      - at_s: 35           # mission time 41 s, 10 s after the third free-swing poke
        swing_control: on
  - kind: land
    duration_s: 6
    swing_control: on

sim:
  seed: 7
  disturbances:            # at_s is mission time; the hold starts at 6 s
    - {at_s: 11, body: load, swing_deg: 15, direction_deg: 0}
    - {at_s: 21, body: load, swing_deg: 15, direction_deg: 0}
    - {at_s: 31, body: load, swing_deg: 15, direction_deg: 0}
    - {at_s: 46, body: load, swing_deg: 15, direction_deg: 0}
    - {at_s: 56, body: load, swing_deg: 15, direction_deg: 0}
    - {at_s: 66, body: load, swing_deg: 15, direction_deg: 0}
