"""Protocol layer: the frames of config/titan.dbc, encoded and decoded."""
