faults:
  packet_loss: 1.5
