# The thesis's system check (4.4.2): FMA threshold 10 lbf on X, 0 (unsupervised) on the other DOFs.
# Use: titan driver --config config/examples/fma-10lbf-x.yaml
control:
  fma:
    thresholds: [10 lbf, 0 lbf, 0 lbf, 0 lbf*in, 0 lbf*in, 0 lbf*in]
    actions: [accommodate, accommodate, accommodate, freeze, freeze, freeze]
