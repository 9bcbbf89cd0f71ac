# zenoh: peer mode, multicast scouting off; only loopback unless you say otherwise.
telemetry:
  listen: [tcp/127.0.0.1:7447]
  connect: []
  telemetry_rate: 50 Hz
  status_rate: 5 Hz
  stale_timeout: 500 ms
