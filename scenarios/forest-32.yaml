# forest-32: thirty-two drones through forest-16's forest, on a ring of 9 m.
# Tests: scale (32 agents, 992 directed pairs, 31 neighbours each), matching with up to
# 31 neighbours per frame and 36 camera slots (at least 5 empty, so fakes appear).
# Expect: lockstep, networked, on the 2-core machine: RPE at most 1.5 x forest-16's
# lockstep RPE (docs/performance.md has the figures and the realtime factor).
name: forest-32
description: thirty-two drones, 52 m through forest-16's forest
seed: 16
duration_s: 26
rate_hz: 10
world:
  area_m: [70, 30, 3]
  forest:
    count: 450
    radius_m: [0.15, 0.4]
    clearance_m: 0.4
formation:
  facing: centre
  yaw_wobble_deg: 20
  drones: 32
  radius_m: 9.0
  spin_rad_s: 0.02
trajectory:
  start_m: [-26, 0]
  length_m: 52
sensors:
  camera:
    slots: 36
