# The control loop, impedance, FMA and the stability guard.
control:
  rate: 50 Hz                 # the thesis's loop; the driver holds 500 Hz and more
  approach: position          # position | torque
  # Target impedance per DOF: X, Y, Z (N, m), roll, pitch, yaw (N m, rad).
  # Z is the contact axis: stiffness alpha * K_e = 0.02 * 1.96e4 lbf/in = 392 lbf/in.
  # The simulated arm's joints are valve-controlled hydraulics: in contact the valve pumps oil into a
  # blocked actuator, so the force integrates the position error (about 8.5e5 N/(m s) along Z). The
  # position-based loop is then L = G0 e^{-sT} / (s Z(s)): it needs little damping (b much larger than
  # K / 40 gives a slow, barely damped force oscillation) and a small target mass. Z: 62 deg margin.
  impedance:
    mass:      [5 kg, 5 kg, 5 kg, 5 kg*m^2, 5 kg*m^2, 5 kg*m^2]
    damping:   [2.0e4 N*s/m, 2.0e4 N*s/m, 1500 N*s/m, 2000 N*m*s, 2000 N*m*s, 2000 N*m*s]
    stiffness: [1.0e6 N/m, 1.0e6 N/m, 392 lbf/in, 1.0e6 N*m, 1.0e6 N*m, 1.0e6 N*m]
  # Torque based (TIRT tracking, control.torque_impedance): softer on the free DOFs, the same contact DOF.
  # The static contact force comes from this impedance alone: PID tracking of the TIRT, and in contact a
  # force loop on K (x_r - x) with integral action (gains in control.torque_impedance.ContactGains).
  torque_impedance:
    mass:      [5 kg, 5 kg, 5 kg, 5 kg*m^2, 5 kg*m^2, 5 kg*m^2]
    damping:   [3000 N*s/m, 3000 N*s/m, 1500 N*s/m, 3000 N*m*s, 3000 N*m*s, 3000 N*m*s]
    stiffness: [5.0e4 N/m, 5.0e4 N/m, 392 lbf/in, 5.0e4 N*m, 5.0e4 N*m, 5.0e4 N*m]
  # FMA (thesis 4.4.2): 20 lbf on the contact DOF, 0 (unsupervised) on the others.
  fma:
    thresholds: [0 N, 0 N, 20 lbf, 0 N*m, 0 N*m, 0 N*m]
    actions: [accommodate, accommodate, accommodate, freeze, freeze, freeze]
  stability:
    # The simulated arm's loop in contact along Z, in the form of 3.21 (k_m x_c = (m_c s^2 + b_m s + k_m) x):
    # k_e k_m / b_m = G0 = 8.5e5 N/(m s) with k_m / b_m far below the crossover, i.e. the valve's integral
    # action. (The free-space step response fits k_m 1.17e4 N/m, b_m 656 N s/m, m_c 21.8 kg:
    # sim_device.plant.identify_cartesian_loop; its boundary is compared in titan experiment stability-sweep.)
    joint_loop: {km: 8.5e5 N/m, bm: 3.43e6 N*s/m, mc: 1.0}
    environment_stiffness: 1.96e4 lbf/in
    # m of the thesis's torque loop f_c = m x'' (3.28; the computed-torque law). The driver's torque based
    # approach uses TIRT tracking, guarded with joint_loop instead (control.cartesian.tracking_guard).
    torque_loop_mass: 21.8
    phase_margin_deg: 30
  rate_limits: [2 in/s, 2 in/s, 2 in/s, 10 deg/s, 10 deg/s, 10 deg/s]
  joint_jog_limit: 10 deg/s
  # Operator limits (console and control socket): 50 lbf keeps FMA supervision meaningful (the thesis ran
  # 10 and 20 lbf; the JR3's Z rating is 4000 lbf); moments: 50 lbf at the 0.22 m tool lever.
  limits:
    fma_max: [50 lbf, 50 lbf, 50 lbf, 50 N*m, 50 N*m, 50 N*m]
    max_move_speed_fraction: 1.0
    # A release asks for confirmation beyond this (the servos would drive the joint back to its command).
    # The simulated servos lag a full-speed joint move by up to 3.4 deg: a fault in the middle of one
    # leaves that much, and its release is confirmed.
    release_confirm_distance: 2 deg
  rejected_frames_freeze: 5   # cyclic frames of one node (or the JR3) rejected in a row -> freeze
  rate_expiry: 200 ms
  parameter_ramp_time: 500 ms
