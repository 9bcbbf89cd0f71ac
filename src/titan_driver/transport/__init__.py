"""Transport layer: opening a python-can bus, kernel filters, error frames and bus state."""
