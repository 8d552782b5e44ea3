rate_hz: -10
