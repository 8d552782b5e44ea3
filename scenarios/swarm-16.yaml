# swarm-16: 16 drones on a lattice in a forest, for the scale of bounded neighbourhoods.
# Lattice: 4 x 4 drones 14 m apart (rows along y, the last one short where N is
# not rows x cols), facing the centre, turning at 0.02 rad/s as a rigid body, 52 m at 2 m/s
# in 26 s through forest-16's forest density (450 trees per 2100 m^2: 1935 trees on
# 122 x 74 m, the formation's sweep plus 6 m). UWB range 30 m, radio range 32 m (no loss),
# float32 encoding (compact carries at most 64 drones); matcher, rate and duration of
# forest-16; 8 camera slots and a 25 m camera (the
# nearest and diagonal neighbours, 14 and 19.8 m); each agent estimates its 8 nearest.
# The swarm-16/32/64/128 files differ only in the drone count and the area (docs/scenarios.md).
# Measured (the world alone, seed 16), others within UWB range, min / median / max:
#   interior drones (all 8 lattice neighbours, 4 of them): 10 / 10 / 10 at t = 0, the same
#   over the flight (rigid); every drone: 5 / 7 / 10. Heard by radio (32 m): 7 / 10 / 14.
#   16.6 visible pairs per frame, 68% of the would-be-visible pairs blocked by a trunk,
#   1.04 real detections per drone-frame before misses, fakes in 53% of the drone-frames.
# Offline (this 2-core machine, K = 8, benchmarks/scale.py):
#   29 s wall, RPE 2.16 m over the pairs estimated, match F1 0.76 (every agent
#   tracking all 15 others, with the 15 m camera: 39 s, RPE 6.91 m, F1 0.58).
name: swarm-16
description: 16 drones on a 14 m lattice, 52 m through forest-16's forest density
seed: 16
duration_s: 26
rate_hz: 10
world:
  area_m: [122, 74, 3]
  forest:
    count: 1935
    radius_m: [0.15, 0.4]
    clearance_m: 0.4
formation:
  layout: lattice
  drones: 16
  spacing_m: 14.0
  facing: centre
  yaw_wobble_deg: 20
  spin_rad_s: 0.02
trajectory:
  start_m: [-26, 0]
  length_m: 52
sensors:
  camera:
    range_m: 25         # sees the lattice's nearest and diagonal neighbours (14, 19.8 m)
  uwb:
    max_range_m: 30
estimator:
  max_neighbours: 8     # chosen by measurement (docs/performance.md, "Scale")
network:
  radio_range_m: 32
  encoding: float32
