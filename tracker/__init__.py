"""tracker part of the ES-UAV toolkit."""
