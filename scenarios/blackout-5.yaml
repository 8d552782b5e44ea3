# blackout-5: los-5 where cameras go dark in bursts (occlusion bursts).
# Tests: drones 0 and 1 see nothing from 5 s to 8 s, drone 2 from 10 s to 14 s, and every
# camera from 16 s to 17 s; in those windows only odometry, UWB and the neighbours' shared
# observations hold the estimates. Also a fake-detection burst (every empty slot holds a
# fake with probability 0.5) from 12 s to 13 s.
# Expect: RPE grows during each blackout (measured, swarm RPE per second: 0.1 m before,
# 0.3-0.45 m in the first two, back to 0.1 m after them). After the all-camera second the
# priors have drifted beyond Simple Match's 8-degree gate and the swarm RPE stays near
# 0.5-0.6 m to the end: a known limit of the baseline matcher without relocalization.
name: blackout-5
description: los-5 with camera blackouts and a fake-detection burst
seed: 2
duration_s: 20
rate_hz: 10
world:
  forest:
    count: 0
formation:
  facing: centre
  yaw_wobble_deg: 20
  drones: 5
  radius_m: 4.0
trajectory:
  start_m: [-20, 0]
  length_m: 40
faults:
  camera_blackouts:
    - {start_s: 5.0, end_s: 8.0, drones: [0, 1]}
    - {start_s: 10.0, end_s: 14.0, drones: [2]}
    - {start_s: 16.0, end_s: 17.0, drones: [0, 1, 2, 3, 4]}
  fake_bursts:
    - {start_s: 12.0, end_s: 13.0, fake_prob: 0.5}
