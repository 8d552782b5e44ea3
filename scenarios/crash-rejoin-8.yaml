# crash-rejoin-8: forest-8 where drone 3's agent is SIGKILLed at 20 s and restarted at 25 s.
# Tests: the neighbours see it go (Zenoh liveliness) and keep estimating it from their
# detections and its held motion; the restarted agent has no prior, so it starts from a
# neighbour's shared state (T_i_j = inv(T_s_i) T_s_j) and re-anchors the borrowed view on
# its own detections; no ground truth is used. The world waits for the planned changes,
# so the run stays reproducible in lockstep.
# Expect: drone 3 publishes again after 25 s and its RPE is back to its pre-crash level
# within a few frames.
name: crash-rejoin-8
description: forest-8, agent 3 killed at 20 s and restarted at 25 s
seed: 8
duration_s: 32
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
  start_m: [-32, 0]
  length_m: 64
faults:
  crashes:
    - {drone: 3, at_s: 20.0, restart_after_s: 5.0}
