"""Devices layer: one client per bus node (servo processors; the JR3 lives in the jr3 package)."""
