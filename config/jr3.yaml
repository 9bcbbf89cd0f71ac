# The JR3 force/torque sensor on a jr3-mbed-firmware-can board (ratings from appendix A).
jr3:
  node_id: 8
  force_full_scale: [1000 lbf, 1000 lbf, 4000 lbf]
  moment_full_scale: [4000 lbf*in, 4000 lbf*in, 4000 lbf*in]
  force_resolution: 11.8 ozf
  moment_resolution: 1.5 lbf*in
  filter_cutoff: 31.25 Hz
  stale_timeout: 200 ms        # 10 cycles at 50 Hz without a reading: stale
  zero_delay: 100 ms
