"""The console's panels, grouped by area; each renders from plain payload dicts."""
