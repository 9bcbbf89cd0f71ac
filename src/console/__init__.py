"""The operator console (Textual): applications layer, a zenoh client of the driver."""
