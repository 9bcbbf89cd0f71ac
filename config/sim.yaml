# The simulated device: joint loops, hydraulics, the plate and the JR3.
sim:
  inner_rate: 1000 Hz
  seed: 0
  plate:                      # a clamped 1/2-inch steel plate below the ready pose
    point: [1.2 m, 0.0 m, 0.288 m]  # 0.19 m (15 s at 0.5 in/s) below the ready tool point
    normal: [0, 0, 1]
    stiffness: 1.96e4 lbf/in
    damping: 2000 N*s/m
    friction: 0.005           # ball roller: nearly frictionless
  jr3_noise: 1.0 N
  jr3_offset: 5.0 N
  boot_time: 50 ms
