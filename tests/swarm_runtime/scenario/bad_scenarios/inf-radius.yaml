formation:
  radius_m: .inf
