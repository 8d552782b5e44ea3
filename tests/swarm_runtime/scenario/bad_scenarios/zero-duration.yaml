duration_s: 0
