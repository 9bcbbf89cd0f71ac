"""The simulated Titan II: servo processors, hydraulic joints, arm, plate and JR3, speaking only CAN."""
