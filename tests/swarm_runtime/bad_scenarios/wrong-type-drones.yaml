formation:
  drones: [5]
