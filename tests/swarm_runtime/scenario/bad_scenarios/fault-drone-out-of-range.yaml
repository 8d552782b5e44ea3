formation:
  drones: 4
faults:
  camera_blackouts:
    - {start_s: 1, end_s: 2, drones: [7]}
