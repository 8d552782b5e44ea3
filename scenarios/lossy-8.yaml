# lossy-8: forest-8 with 30% packet loss on every directed agent link.
# Tests: lost PVO (the neighbour's motion is held: the mean of its last increments, with
# a larger process noise) and lost poses (fewer shared observations in the PGO). Loss is
# drawn per (seed, link, topic, frame), so lockstep runs stay reproducible.
# Expect: RPE at most 1.5 x forest-8's (measured: 0.285 m vs 0.250 m); the run's
# metrics.json reliability section counts the dropped messages per agent.
name: lossy-8
description: forest-8 with 30% loss on every link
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
  packet_loss: 0.3
