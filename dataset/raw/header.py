"""The ASCII ``% key value`` header of Prophesee RAW and DAT files, and the sensor geometry it implies."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from dataset.errors import EsuavError

MAX_HEADER_BYTES = 1 << 20

# plugin_name substrings -> (width, height), px; first match wins
PLUGIN_GEOMETRY = (
    ("imx636", (1280, 720)),
    ("evk4", (1280, 720)),
    ("evk5", (1280, 720)),
    ("gen41", (1280, 720)),
    ("gen4", (1280, 720)),
    ("imx646", (1280, 720)),
    ("genx320", (320, 320)),
    ("gen31", (640, 480)),
    ("gen3", (640, 480)),
    ("imx8", (640, 480)),
)


@dataclass
class Header:
    """A parsed header: ``fields`` (key -> value, last wins), ``lines`` (raw text lines) and ``size`` (bytes)."""

    fields: dict = field(default_factory=dict)
    lines: list = field(default_factory=list)
    size: int = 0

    @property
    def format_spec(self) -> dict:
        """``% format EVT3;height=720;width=1280`` as ``{"name": "EVT3", "height": "720", ...}`` (empty if absent)."""
        spec = self.fields.get("format")
        parts = [s.strip() for s in (spec or "").split(";") if s.strip()]
        if not parts:  # absent, or only separators ('% format ;')
            return {}
        out = {"name": parts[0].upper()}
        for s in parts[1:]:
            k, _, v = s.partition("=")
            out[k.strip().lower()] = v.strip()
        return out


def read_header(f, path: str) -> Header:
    """Reads the ``%`` lines at the start of an open binary file; leaves ``f`` at the first data byte.

    The header ends after a ``% end`` line or at the first line that does not start with ``%``.
    """
    h = Header()
    f.seek(0)
    pos = 0
    while True:
        first = f.read(1)
        if first != b"%":
            break
        line = first + f.readline()
        if not line.endswith(b"\n"):
            raise EsuavError("header line is not terminated (file cut inside its header?)", path=path)
        pos += len(line)
        if pos > MAX_HEADER_BYTES:
            raise EsuavError("header is longer than 1 MiB: not a RAW/DAT file?", path=path)
        text = line[1:].decode("ascii", "replace").strip()
        h.lines.append(text)
        if text == "end":
            h.size = pos
            f.seek(pos)
            return h
        key, _, value = text.partition(" ")
        if key:
            h.fields[key.lower()] = value.strip()
    h.size = pos
    f.seek(pos)
    return h


def geometry(h: Header, path: str, width: int | None, height: int | None, *,
             required: bool = True) -> tuple[int, int, str] | None:
    """Sensor (width, height, origin) from ``% format``, ``% geometry``, ``% Width/Height``, ``plugin_name``,
    or the user's ``width``/``height``; raises (or returns None when not ``required``) when none gives it."""
    spec = h.format_spec
    if "width" in spec and "height" in spec:
        try:
            return _dims(int(spec["width"]), int(spec["height"]), "format", h, path)
        except ValueError:
            raise EsuavError(f"bad geometry in '% format {h.fields.get('format')}'", path=path) from None
    g = h.fields.get("geometry")
    if g:
        m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", g)
        if not m:
            raise EsuavError(f"bad '% geometry {g}' header line", path=path)
        return _dims(int(m.group(1)), int(m.group(2)), "geometry", h, path)
    if "width" in h.fields and "height" in h.fields:
        try:
            return _dims(int(h.fields["width"]), int(h.fields["height"]), "header", h, path)
        except ValueError:
            raise EsuavError("bad '% Width' / '% Height' header lines", path=path) from None
    if width is not None and height is not None:
        return int(width), int(height), "user"
    plugin = h.fields.get("plugin_name", "").lower()
    for key, (w, hh) in PLUGIN_GEOMETRY:
        if key in plugin:
            return w, hh, f"plugin_name {h.fields['plugin_name']}"
    if not required:
        return None
    raise EsuavError("header gives no sensor geometry (no % format / % geometry / known plugin_name); "
                     "pass --width and --height", path=path)


def _dims(w: int, hh: int, origin: str, h: Header, path: str) -> tuple[int, int, str]:
    """Header geometry, refused unless both sides are 1 .. 65536 px (the event file's uint16 coordinates)."""
    if not (0 < w <= 65536 and 0 < hh <= 65536):
        raise EsuavError(f"impossible sensor geometry {w}x{hh} in the header ({origin})", path=path)
    return w, hh, origin
