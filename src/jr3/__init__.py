"""JR3 six-axis force/torque sensor over CAN (jr3-mbed-firmware-can protocol): devices layer."""
