formation:
  drones: 1000
