# The CAN bus, in python-can's terms. Leave interface/channel unset to use python-can's own
# configuration (~/.canrc, CAN_INTERFACE / CAN_CHANNEL), else the embedded default (virtual).
# `--bus INTERFACE:CHANNEL` on the command line overrides this file.
bus:
  bitrate: 1000000           # bit/s: CAN 2.0 classic at 1 Mbit/s
