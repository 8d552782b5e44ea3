faults:
  topic_loss:
    sensors: 0.5
