sensors:
  camera:
    fov: 120
