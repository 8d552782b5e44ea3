# wifi-16: forest-16 over a radio link: 40 ms mean one-way delay with 15 ms jitter, 10%
# loss and a 4 kB/s rate cap on what each agent sends.
# Tests: asynchronous estimation (docs/reliability.md "Delay, jitter and a rate cap"). In
# lockstep every message then arrives at least one frame after the frame it describes:
# a neighbour's odometry increment amends the propagation late (out-of-sequence), its
# front end is brought to the current frame through both drones' odometry. In realtime a
# message arrives 40 +- 15 ms after it was sent. The cap (token bucket of 1 kB, a queue of
# 4 kB) is above what an agent sends here (about 1.4 kB/s), so it shapes bursts but drops
# nothing; see docs/reliability.md for where a tighter cap breaks the estimate.
# Expect: realtime RPE at most 1.5 x forest-16's realtime RPE; lockstep runs reproducible
# (every delay, jitter and loss decision is seeded).
name: wifi-16
description: forest-16 over a radio link (delay, jitter, loss, rate cap)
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
  drones: 16
  radius_m: 7.0
  spin_rad_s: 0.02
trajectory:
  start_m: [-26, 0]
  length_m: 52
sensors:
  camera:
    slots: 20
faults:
  packet_loss: 0.1
  delay:
    mean_ms: 40
    jitter_ms: 15
  rate_cap:
    bytes_per_s: 4000
