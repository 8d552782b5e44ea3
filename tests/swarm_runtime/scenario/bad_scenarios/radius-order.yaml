world:
  forest:
    radius_m: [0.5, 0.1]
