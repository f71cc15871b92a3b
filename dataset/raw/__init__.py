"""Prophesee RAW encodings: Numba kernels that decode and encode EVT 3.0, EVT 2.0 / 2.1 and DAT words."""
