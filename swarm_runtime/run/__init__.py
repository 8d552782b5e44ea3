"""Running and recording a swarm: the launcher, the offline driver, the run-directory
recorder, MCAP recordings, replay and the live monitor."""
