sensors:
  camera:
    fov_deg: 400
