"""rovid: robot daemon for Robotic Visual Instructions."""
