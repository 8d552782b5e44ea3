seed: seven
