"""The ASUMOT detector on the shared tracker core (see docs/detector.md)."""
