sensors:
  camera:
    miss_prob: -0.1
