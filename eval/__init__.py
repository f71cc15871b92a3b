"""eval part of the ES-UAV toolkit."""
