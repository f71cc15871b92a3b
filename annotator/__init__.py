"""annotator part of the ES-UAV toolkit."""
