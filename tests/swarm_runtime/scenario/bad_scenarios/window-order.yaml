faults:
  partitions:
    - {start_s: 10, end_s: 5, groups: [[0, 1], [2, 3]]}
