"""Arm layer: Titan II kinematics (forward, inverse, Jacobian) and joint/Cartesian conversion."""
