"""Event I/O for the ES-UAV toolkit: readers for every supported recording format, the event file, synthetic scenes.

Events in memory are a struct of arrays (:class:`dataset.events.Events`): ``x, y: uint16`` (px),
``t: int64`` (us), ``p: uint8`` (1 = ON, 0 = OFF).
"""

from dataset.errors import EsuavError
from dataset.events import Events

__all__ = ["EsuavError", "Events"]
