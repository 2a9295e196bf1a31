# System identification: what `offboard identify` needs, in under a minute of flight.
# Timeline (mission time): take-off 0-5 s; quiet hold 5-11 s (hover thrust, cable length);
# doublets 11-27 s (the inner loop's roll and pitch response); a poke with swing control off
# at 28 s and 17 s of free swing (the load's drag); land 45-51 s.
# In the lab, poke the load by hand at the start of the free-swing hold (about 15 deg).
# Then:  offboard identify LOG.mcap --out rig.yaml --plot out/identify
name: identify
description: >
  One vehicle holds the load still, then flies roll and pitch doublets of 3 deg, then lets a
  15 deg poke swing freely with swing control off, and lands.

vehicles:
  - name: q1
    mocap_body: quad1
    connection: udpin://0.0.0.0:14540
    mass_kg: 0.5
    hover_thrust: 0.5                     # what identify measures

load:
  mocap_body: load
  mass_kg: 0.022
  cable_lengths_m: [1.0]

# the paper rig's gains (the schema's defaults), as the paper's figures are flown;
# `gains: auto`, or no `gains:` at all, designs them from the rig (docs/tuning.md)
gains: {}
tasks:
  - kind: takeoff
    height_m: 1.0
    duration_s: 5
  - kind: hold
    name: quiet
    duration_s: 6
    swing_control: on
  - kind: hold
    name: doublets
    duration_s: 16
    swing_control: on
    doublet_deg: 3
    doublet_s: 0.3
  - kind: hold
    name: free swing
    duration_s: 18
    swing_control: off
  - kind: land
    duration_s: 6
    swing_control: on

sim:
  seed: 11
  disturbances:
    - {at_s: 28, body: load, swing_deg: 15, direction_deg: 30}
