"""Constants of the event I/O that light modules (the command line's parser modules) need without NumPy."""

DEFAULT_CHUNK = 1 << 20  # events per chunk (about 13 MiB of arrays)
DEFAULT_MAX_GAP_US = 10_000_000  # esuav convert / info refuse a longer time gap between two events unless --allow-gaps
