# los-5: the clean baseline, nothing in the way.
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
  drones: 5
  radius_m: 4.0
trajectory:
  start_m: [-20, 0]
  length_m: 40
