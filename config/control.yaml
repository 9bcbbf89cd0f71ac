# The control loop, impedance, FMA and the stability guard.
control:
  rate: 50 Hz                 # the thesis's loop; the driver holds 500 Hz and more
  approach: position          # position | torque
  # Target impedance per DOF: X, Y, Z (N, m), roll, pitch, yaw (N m, rad).
  # Z is the contact axis: stiffness alpha * K_e = 0.02 * 1.96e4 lbf/in = 392 lbf/in.
  impedance:
    mass:      [50 kg, 50 kg, 50 kg, 5 kg*m^2, 5 kg*m^2, 5 kg*m^2]
    damping:   [2.0e5 N*s/m, 2.0e5 N*s/m, 2.0e5 N*s/m, 2000 N*m*s, 2000 N*m*s, 2000 N*m*s]
    stiffness: [1.0e6 N/m, 1.0e6 N/m, 392 lbf/in, 1.0e4 N*m, 1.0e4 N*m, 1.0e4 N*m]
  # FMA (thesis 4.4.2): 20 lbf on the contact DOF, 0 (unsupervised) on the others.
  fma:
    thresholds: [0 N, 0 N, 20 lbf, 0 N*m, 0 N*m, 0 N*m]
    actions: [accommodate, accommodate, accommodate, freeze, freeze, freeze]
  stability:
    joint_loop: {km: 5.0e6 N/m, bm: 1.0e5 N*s/m, mc: 150}
    environment_stiffness: 1.96e4 lbf/in
    torque_loop_mass: 150
    phase_margin_deg: 30
  rate_limits: [2 in/s, 2 in/s, 2 in/s, 10 deg/s, 10 deg/s, 10 deg/s]
  joint_jog_limit: 10 deg/s
  rate_expiry: 200 ms
  parameter_ramp_time: 500 ms
