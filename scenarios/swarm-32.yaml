# swarm-32: 32 drones on a lattice in a forest, for the scale of bounded neighbourhoods.
# Lattice: 5 x 7 drones 14 m apart (rows along y, the last one short where N is
# not rows x cols), facing the centre, turning at 0.02 rad/s as a rigid body, 52 m at 2 m/s
# in 26 s through forest-16's forest density (450 trees per 2100 m^2: 3168 trees on
# 154 x 96 m, the formation's sweep plus 6 m). UWB range 30 m, radio range 32 m (no loss),
# float32 encoding (compact carries at most 64 drones); matcher, rate and duration of
# forest-16; 8 camera slots and a 25 m camera (the
# nearest and diagonal neighbours, 14 and 19.8 m); each agent estimates its 8 nearest.
# The swarm-16/32/64/128 files differ only in the drone count and the area (docs/scenarios.md).
# Measured (the world alone, seed 16), others within UWB range, min / median / max:
#   interior drones (all 8 lattice neighbours, 10 of them): 10 / 11 / 13 at t = 0, the same
#   over the flight (rigid); every drone: 5 / 9 / 13. Heard by radio (32 m): 7 / 12 / 19.
#   34.2 visible pairs per frame, 69% of the would-be-visible pairs blocked by a trunk,
#   1.07 real detections per drone-frame before misses, fakes in 51% of the drone-frames.
name: swarm-32
description: 32 drones on a 14 m lattice, 52 m through forest-16's forest density
seed: 16
duration_s: 26
rate_hz: 10
world:
  area_m: [154, 96, 3]
  forest:
    count: 3168
    radius_m: [0.15, 0.4]
    clearance_m: 0.4
formation:
  layout: lattice
  drones: 32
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
