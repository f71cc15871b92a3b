"""What every reader returns: metadata plus a streaming iterator of event chunks."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator, Protocol

from dataset.defaults import DEFAULT_CHUNK  # noqa: F401  (the readers import it from here)
from dataset.events import Events


@dataclass(frozen=True)
class RecordingInfo:
    """Metadata of a recording.

    Attributes:
        width, height: sensor geometry, px.
        format: format name (``"evt3"``, ``"evt2"``, ``"evt21"``, ``"dat"``, ``"esuav-h5"``, ...).
        source: the path the events come from.
        n_events: event count when known without a full decode (None otherwise).
        t_start_us, t_end_us: first and last timestamps when known cheaply (None otherwise).
        extra: format-specific facts (header fields, serial number, ...).
    """

    width: int
    height: int
    format: str
    source: str
    n_events: int | None = None
    t_start_us: int | None = None
    t_end_us: int | None = None
    extra: dict = field(default_factory=dict)


class Recording(Protocol):
    """A readable recording: ``info`` and ``chunks()`` (each call starts again from the first event)."""

    info: RecordingInfo

    def chunks(self, chunk_size: int = DEFAULT_CHUNK) -> Iterator[Events]:
        """Yields consecutive event chunks of at most about ``chunk_size`` events, in file order."""
        ...
