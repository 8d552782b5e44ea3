# forest-8: eight drones through a random forest (70 x 30 x 3 m, 350 trees).
# Formation: drones on a circle, each facing the circle's centre (a 180-degree camera sees
# its teammates), flying along the path; see docs/scenarios.md.
# Tests: matching with many neighbours, frequent occlusion and fakes (12 slots for at
# most 7 real neighbours, so >= 5 empty slots and a fake in > 40% of the drone-frames),
# and UWB NLOS bias. Trees keep 0.4 m + their radius from every drone path, so they
# stand in the lanes between the drones' paths; the ring spins slowly (0.02 rad/s) so
# the lanes stay open (a fast spin sweeps the ring's inside and leaves no tree there).
# Expect: about 25% of would-be-visible pairs blocked, ~3 real detections per drone-frame,
# fakes in ~60% of drone-frames; 52 m at 2 m/s in 26 s.
name: forest-8
description: eight drones, 52 m through a random forest
seed: 8
duration_s: 26
rate_hz: 10
world:
  area_m: [70, 30, 3]
  forest:
    count: 350
    radius_m: [0.15, 0.4]
    clearance_m: 0.4
formation:
  facing: centre        # cameras look at the formation centre, where the teammates are
  yaw_wobble_deg: 20    # plus a slow per-drone yaw wobble, so views change
  drones: 8
  radius_m: 6.0
  spin_rad_s: 0.02
trajectory:
  start_m: [-26, 0]
  length_m: 52
sensors:
  camera:
    slots: 12
