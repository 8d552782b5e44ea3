# forest-16: sixteen drones through a random forest (70 x 30 x 3 m, 450 trees).
# Formation: drones on a circle, each facing the circle's centre (a 180-degree camera sees
# its teammates), flying along the path; see docs/scenarios.md.
# Tests: scale (16 agents, 240 directed pairs), matching with many neighbours per frame,
# occlusion, fakes (20 slots for at most 15 real neighbours, so >= 5 empty slots and a
# fake in > 40% of the drone-frames) and UWB NLOS bias. Trees keep 0.4 m + their radius
# from every drone path; the 7 m ring spins slowly (0.02 rad/s) to keep lanes for them.
# Expect: about 20% of would-be-visible pairs blocked, ~7 real detections per drone-frame,
# fakes in ~75% of drone-frames; 52 m at 2 m/s in 26 s.
name: forest-16
description: sixteen drones, 52 m through a random forest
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
  facing: centre        # cameras look at the formation centre, where the teammates are
  yaw_wobble_deg: 20    # plus a slow per-drone yaw wobble, so views change
  drones: 16
  radius_m: 7.0
  spin_rad_s: 0.02
trajectory:
  start_m: [-26, 0]
  length_m: 52
sensors:
  camera:
    slots: 20
