# nlos-5: heavy occlusion with few drones.
# Formation: drones on a circle, each facing the circle's centre (a 180-degree camera sees
# its teammates), flying along the path; see docs/scenarios.md.
# Tests: the matcher and the PGO when vision is often blocked (non-line-of-sight), and the
# UWB NLOS bias (ranges through a trunk read long by nlos_bias_m * (1 + 0.5|N(0,1)|)).
# Five drones fly a slowly spinning 5 m ring through a dense strip of forest (60 x 20 m)
# plus four thick explicit trunks placed inside the ring, clear of every drone path.
# Expect: about 40% of the pairs that would be seen without trees are blocked; fewer
# real detections than in los-5, fakes in about half of the drone-frames; the estimate
# degrades but should stay bounded thanks to UWB and odometry.
name: nlos-5
description: five drones through a dense forest strip, about half the sight lines blocked
seed: 55
duration_s: 20
rate_hz: 10
world:
  area_m: [60, 20, 3]
  forest:
    count: 250
    radius_m: [0.2, 0.5]
    clearance_m: 0.4
  obstacles:
    - {x_m: -10.75, y_m: -0.5, radius_m: 0.6}
    - {x_m: -7.0, y_m: -1.0, radius_m: 0.6}
    - {x_m: 1.0, y_m: -2.75, radius_m: 0.6}
    - {x_m: 4.75, y_m: -2.75, radius_m: 0.6}
formation:
  facing: centre        # cameras look at the formation centre, where the teammates are
  yaw_wobble_deg: 20    # plus a slow per-drone yaw wobble, so views change
  drones: 5
  radius_m: 5.0
  spin_rad_s: 0.02
trajectory:
  start_m: [-20, 0]
  length_m: 40
