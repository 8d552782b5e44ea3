network:
  mode: mesh
