"""Estimation: least squares on the flight, the anticipation nets, their data, training and files."""
