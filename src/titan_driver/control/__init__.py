"""Control and safety layer: impedance control, TIRT, stiffness estimation, stability, FMA, loop."""
