# los-5: the clean baseline, nothing in the way.
# Formation: drones on a circle, each facing the circle's centre (a 180-degree camera sees
# its teammates), flying along the path; see docs/scenarios.md.
# Tests: matching and PGO with full line of sight: only the camera's FOV, the LED cone,
# misses and fakes decide what is seen; UWB ranges have no NLOS bias.
# Expect: the best accuracy of the shipped scenarios; zero blocked pairs; use it as the
# reference when a change makes nlos-5 or the forests worse.
name: los-5
description: five drones in open air, no obstacles
seed: 2
duration_s: 20
rate_hz: 10
world:
  forest:
    count: 0
  obstacles: []
formation:
  facing: centre        # cameras look at the formation centre, where the teammates are
  yaw_wobble_deg: 20    # plus a slow per-drone yaw wobble, so views change
  drones: 5
  radius_m: 4.0
trajectory:
  start_m: [-20, 0]
  length_m: 40
