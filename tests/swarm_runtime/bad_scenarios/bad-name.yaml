name: "my scenario!"
