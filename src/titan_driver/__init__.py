"""Titan: driver for the Schilling Titan II hydraulic manipulator and its JR3 sensor, on CAN.

Layers, each importing only from those below it (DESIGN.md section 3)::

    apps        driver service, experiments, CLI          titan_driver.apps, console
    control     impedance, TIRT, estimator, FMA, loop     titan_driver.control
    arm         kinematics, joint/Cartesian conversion    titan_driver.arm
    devices     servo-processor and JR3 clients           titan_driver.devices, jr3
    protocol    frames from config/titan.dbc              titan_driver.protocol
    transport   python-can bus, filters, bus state        titan_driver.transport

``titan_driver.errors``, ``titan_driver.units`` and ``titan_driver.config`` sit below all of
them and may be used by every layer.
"""

__version__ = "0.1.0"
