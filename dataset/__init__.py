"""Event I/O for the ES-UAV toolkit: readers for every supported recording format, the event file, synthetic scenes.

Events in memory are a struct of arrays (:class:`dataset.events.Events`): ``x, y: uint16`` (px),
``t: int64`` (us), ``p: uint8`` (1 = ON, 0 = OFF).
"""

from dataset.errors import EsuavError

__all__ = ["EsuavError", "Events"]


def __getattr__(name: str):
    """``Events`` resolves on first use (PEP 562): the command line's parser modules import ``dataset.*``
    without NumPy."""
    if name == "Events":
        from dataset.events import Events

        return Events
    raise AttributeError(f"module 'dataset' has no attribute {name!r}")
