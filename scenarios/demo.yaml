# demo: the quick showcase run (a few seconds of compute).
# Formation: drones on a circle, each facing the circle's centre (a 180-degree camera sees
# its teammates), flying along the path; see docs/scenarios.md.
# Tests: the whole pipeline end to end with every sensor on and default noise: PVO drift,
# UWB ranges, camera detections with misses and fakes, a light forest (40 trees in the
# default 70 x 30 m area) that blocks a sight line now and then.
# Expect: mostly line-of-sight; relative-pose errors settle at a few decimetres; fakes in
# roughly a third to a half of the drone-frames (8 slots, at most 4 real neighbours).
name: demo
description: five drones, light forest, default sensors
seed: 1
duration_s: 20
rate_hz: 10
world:
  forest:
    count: 40
formation:
  facing: centre        # cameras look at the formation centre, where the teammates are
  yaw_wobble_deg: 20    # plus a slow per-drone yaw wobble, so views change
  drones: 5
  radius_m: 4.0
trajectory:
  start_m: [-20, 0]
  length_m: 40
