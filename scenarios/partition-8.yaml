# partition-8: forest-8 whose swarm is cut in two halves for 10 s (from 8 s to 18 s).
# Tests: drones 0-3 and 4-7 cannot hear each other (no PVO, no poses, no state): each
# half keeps estimating the other half from odometry (held motion), its own detections
# and UWB; after healing the shared observations pull everything back.
# Expect: both halves keep estimating; 5 s after healing the RPE is back near its
# pre-partition level.
name: partition-8
description: forest-8, two halves partitioned for 10 s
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
  facing: centre
  yaw_wobble_deg: 20
  drones: 8
  radius_m: 6.0
  spin_rad_s: 0.02
sensors:
  camera:
    slots: 12
trajectory:
  start_m: [-26, 0]
  length_m: 52
faults:
  partitions:
    - {start_s: 8.0, end_s: 18.0, groups: [[0, 1, 2, 3], [4, 5, 6, 7]]}
