"""Applications layer: the driver service, experiments, monitor and the ``titan`` CLI."""
