name: x
sede: 3
