"""Experiments of the thesis run on the simulated station: contact (4.4) and the stability sweep."""
