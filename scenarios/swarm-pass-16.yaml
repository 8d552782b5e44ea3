# swarm-pass-16: swarm-16's lattice breathing, so that pairs leave UWB and radio range and
# come back during the flight (the neighbourhood changes; issue "Scale: bounded
# neighbourhoods"). The spacing is 14 + 4 sin(2 pi t / 26 s) m (18 m at 6.5 s, 10 m at
# 19.5 s); UWB range 30 m, radio range 32 m with a loss growing from 0 at 16 m to 0.2 at
# 32 m (per link and frame); the forest (1987 trees on 122 x 76 m) covers the widest lattice.
# When (from the formation; both directions of each pair):
#   16 pairs two apart in a row or column (28 m at take-off) leave UWB range at 1.1 s and
#   radio range at 2.2 s, and come back into radio range at 10.9 s and UWB range at 12.0 s;
#   24 knight's-move pairs (31.3 m) are heard at take-off, out of radio range 0.4 - 12.7 s,
#   and within UWB range 13.7 - 25.4 s while the lattice contracts; pairs 2 x 2 and 3 apart
#   come within radio range 16.1 - 23.0 s and 17.1 - 22.0 s.
# Measured (the world alone, seed 16), others within UWB range, min / median / max:
#   interior drones (4): 10 / 10 / 10 at t = 0, 8 / 10 / 15 over the flight; every drone:
#   5 / 7 / 10 at t = 0, 3 / 8 / 15 over the flight; heard by radio, with the loss: 1 / 8 / 15.
# Offline (this 2-core machine, K = 8, a 25 m camera as swarm-16): 26 s wall, RPE 5.34 m over
#   the pairs estimated, match F1 0.62 (every agent tracking all 15 others, with the 15 m
#   camera: 38 s, RPE 15.7 m, F1 0.30).
name: swarm-pass-16
description: swarm-16's lattice breathing 14 +- 4 m, pairs out of range and back
seed: 16
duration_s: 26
rate_hz: 10
world:
  area_m: [122, 76, 3]
  forest:
    count: 1987
    radius_m: [0.15, 0.4]
    clearance_m: 0.4
formation:
  layout: lattice
  drones: 16
  spacing_m: 14.0
  breathe_m: 4.0
  breathe_period_s: 26.0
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
  radio_loss_at_range: 0.2
