"""The flight recorder: raw CAN (candump .log) and telemetry (MCAP) on disk, the black box, replay, reports.

The recorder is its own process (``titan record``): a listener on the CAN bus and a subscriber of the
driver's zenoh telemetry, like any monitor, so it costs the control loop nothing and outlives the driver.
"""
