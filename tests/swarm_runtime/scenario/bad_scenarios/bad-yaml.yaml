seed: [1, 2
name: x
