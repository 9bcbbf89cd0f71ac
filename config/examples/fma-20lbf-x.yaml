# The thesis's first series of tests (4.4.2): FMA threshold 20 lbf on X, 0 on the other DOFs.
control:
  fma:
    thresholds: [20 lbf, 0 lbf, 0 lbf, 0 lbf*in, 0 lbf*in, 0 lbf*in]
    actions: [accommodate, accommodate, accommodate, freeze, freeze, freeze]
