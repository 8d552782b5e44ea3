duration_s: .nan
