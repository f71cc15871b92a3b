"""Shared helpers for the readers: classify a ``%`` header from the first bytes of a file."""

from __future__ import annotations


def header_text(head: bytes) -> list[str]:
    """The ``%`` lines at the start of ``head`` (lower-case, without the ``%``)."""
    lines = []
    pos = 0
    while pos < len(head) and head[pos:pos + 1] == b"%":
        end = head.find(b"\n", pos)
        if end < 0:
            break
        lines.append(head[pos + 1:end].decode("ascii", "replace").strip().lower())
        pos = end + 1
        if lines[-1] == "end":
            break
    return lines


def classify_header(head: bytes) -> str | None:
    """``"raw"`` (Prophesee RAW), ``"dat"`` (Prophesee DAT) or None when ``head`` has no ``%`` header."""
    if not head.startswith(b"%"):
        return None
    lines = header_text(head)
    if not lines:
        return None
    for s in lines:
        if s.startswith("evt ") or s.startswith("format evt") or s.startswith("plugin_name"):
            return "raw"
    for s in lines:
        if s.startswith("data file containing") or s.startswith("version"):
            return "dat"
    return "raw"  # a % header of unknown kind: the RAW reader reports what is missing
