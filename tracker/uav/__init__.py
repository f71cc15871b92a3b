"""UAV-level propagation: the blob trackers of one target as one object with its own motion state, which
re-acquires its drone after a loss and covers its fragments (docs/tracker.md, "UAV layer")."""
