# The flight recorder: `titan record`, `titan driver --record DIR`, `titan demo --record DIR`.
# Raw CAN goes to candump .log files, telemetry to MCAP; a segment is one .log + .mcap pair.
record:
  directory: recordings
  rotate_size: 100 MB
  rotate_duration: 10 min
  budget: 2 GB
  flush_interval: 50 ms
  black_box_window: 30 s
  black_box_after: 10 s
  incident_directory: recordings/incidents
  incident_budget: 500 MB
  incident_triggers: [fma_trip, fault, freeze, node_boot, jr3_saturated, jr3_reboot]
