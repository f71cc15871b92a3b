"""CSV / TXT reader: one event per line, comma- or whitespace-separated, four columns in a known order.

The column order comes from (first that applies):

1. ``--format csv-txyp`` (AEB ``ts,x,y,p``), ``csv-xypt`` (AEB / AEMOT ``x,y,p,ts``) or ``csv-xytp``;
2. a header line naming the columns (``t``/``ts``/``timestamp``, ``x``, ``y``, ``p``/``pol``/``polarity``);
3. the data: the one order under which the polarity column holds only -1/0/1 and the time column never goes
   back in the first 1,000 lines (otherwise an error asks for ``--format``).

Lines starting with ``#`` are comments. Times in us when integer-valued; a time column with a decimal point is in
seconds (``time_unit="s"``, converted to us) unless ``time_unit`` says otherwise. Polarity -1 / 0 / 1, > 0 is ON.
Every value is checked (:mod:`dataset.validate`): coordinates whole numbers 0..65535, times finite within
+-2^53 us and non-decreasing; an error names the column and the data row (0-based, header and comments not
counted).
Geometry: ``width``/``height`` given, else the largest coordinates plus one (one extra pass).
"""

from __future__ import annotations

import os
import re
from typing import Iterator

import numpy as np

from dataset import validate
from dataset.errors import EsuavError
from dataset.events import Events
from dataset.readers import register
from dataset.recording import DEFAULT_CHUNK, RecordingInfo

HEADER_NAMES = {"t": ("t", "ts", "timestamp", "timestamps", "time", "t_us", "timestamp_us", "time_us"),
                "x": ("x",), "y": ("y",), "p": ("p", "pol", "polarity", "on")}
ORDERS = ("txyp", "xypt", "xytp")
TIME_UNITS = {"us": 1.0, "ms": 1e3, "s": 1e6}
_NUM = re.compile(rb"^[\s,;+\-0-9.eE]+$")


def _first_lines(path: str, k: int = 1000) -> list[str]:
    out = []
    with open(path, "rb") as f:
        for raw in f:
            s = raw.strip()
            if not s or s.startswith(b"#"):
                continue
            try:
                out.append(s.decode("ascii"))
            except UnicodeDecodeError:
                raise EsuavError("text file is not ASCII: not a CSV/TXT event list", path=path) from None
            if len(out) >= k:
                break
    return out


def _split(line: str, sep: str) -> list[str]:
    return [c for c in (line.split(",") if sep == "," else line.split()) if c != ""]


class TextRecording:
    """A CSV/TXT event list as a :class:`~dataset.recording.Recording`.

    Args:
        path: the file.
        order: column order, a permutation of ``"txyp"`` (None: header line, else inferred).
        time_unit: ``"us"``, ``"ms"`` or ``"s"``; None: us for integers, s for decimals.
        width, height: sensor geometry, px (None: from the data).
    """

    def __init__(self, path: str | os.PathLike, *, order: str | None = None, time_unit: str | None = None,
                 width: int | None = None, height: int | None = None, **_ignored) -> None:
        self.path = os.fspath(path)
        lines = _first_lines(self.path)
        if not lines:
            raise EsuavError("text file holds no event lines", path=self.path)
        self.sep = "," if "," in lines[0] else " "
        first = _split(lines[0], self.sep)
        self.has_header = any(re.search(r"[a-df-zA-DF-Z_]", c) for c in first)
        cols = None
        if self.has_header:
            names = [c.strip().strip('"').lower() for c in first]
            cols = {}
            for role, alts in HEADER_NAMES.items():
                hit = [i for i, nm in enumerate(names) if nm in alts]
                if hit:
                    cols[role] = hit[0]
            if len(cols) < 4 and order is None:
                raise EsuavError(f"CSV header {lines[0]!r} does not name t, x, y and p columns; "
                                 "pass --format csv-txyp or csv-xypt", path=self.path)
            lines = lines[1:]
        if order is not None:
            if sorted(order) != sorted("txyp"):
                raise EsuavError(f"CSV column order {order!r} is not a permutation of 'txyp'")
            cols = {role: order.index(role) for role in "txyp"}
        sample = self._sample(lines)
        if cols is None:
            cols = self._infer(sample)
        self.cols = cols
        self.ncols = len(first)
        tcol = sample[:, cols["t"]] if sample.size else np.zeros(0)
        if time_unit is None:
            decimal = any("." in _split(s, self.sep)[cols["t"]] or "e" in _split(s, self.sep)[cols["t"]].lower()
                          for s in lines[:50])
            time_unit = "s" if decimal else "us"
        if time_unit not in TIME_UNITS:
            raise EsuavError(f"unknown time unit {time_unit!r} (use us, ms or s)")
        self.time_unit = time_unit
        extra = {"columns": "".join(sorted(cols, key=cols.get)), "time_unit": time_unit,
                 "header_line": self.has_header}
        del tcol
        n = None
        if width is None or height is None:
            mx = my = -1
            n = 0
            for c in self._read(DEFAULT_CHUNK, None):
                n += c.size
                if c.size:
                    mx, my = max(mx, int(c.x.max())), max(my, int(c.y.max()))
            if n == 0:
                raise EsuavError("text file holds no events", path=self.path)
            width, height, extra["geometry_from"] = mx + 1, my + 1, "data"
        else:
            extra["geometry_from"] = "user"
        self.info = RecordingInfo(int(width), int(height), "csv", self.path, n_events=n, extra=extra)

    def _sample(self, lines: list[str]) -> np.ndarray:
        rows = []
        for s in lines:
            parts = _split(s, self.sep)
            if len(parts) < 4:
                raise EsuavError(f"line {s!r} has fewer than 4 columns", path=self.path)
            try:
                rows.append([float(v) for v in parts[:max(4, len(parts))]])
            except ValueError:
                raise EsuavError(f"line {s!r} is not numeric", path=self.path) from None
        width = min(len(r) for r in rows) if rows else 4
        return np.array([r[:width] for r in rows], dtype=np.float64).reshape(-1, width)

    def _infer(self, sample: np.ndarray) -> dict:
        fits = []
        for order in ORDERS:
            cols = {role: order.index(role) for role in "txyp"}
            p, t = sample[:, cols["p"]], sample[:, cols["t"]]
            if np.isin(p, (-1.0, 0.0, 1.0)).all() and (np.diff(t) >= 0).all() \
                    and not np.isin(sample[:, cols["x"]], (-1.0, 0.0, 1.0)).all():
                fits.append(order)
        if len(fits) != 1:
            raise EsuavError("cannot tell the CSV column order from the data"
                             + (f" (fits {', '.join(fits)})" if fits else "")
                             + "; add a header line or pass --format csv-txyp / csv-xypt", path=self.path)
        return {role: fits[0].index(role) for role in "txyp"}

    def _read(self, chunk_size: int, geo) -> Iterator[Events]:
        import pandas as pd

        opts = dict(header=None, comment="#", chunksize=max(1, int(chunk_size)), skip_blank_lines=True,
                    usecols=sorted(self.cols.values()), dtype=np.float64, engine="c")
        if self.sep == ",":
            opts["sep"] = ","
        else:
            opts["sep"] = r"\s+"
        if self.has_header:
            opts["skiprows"] = self._header_rows()
        scale = TIME_UNITS[self.time_unit]
        path = self.path
        row0, t_prev = 0, None
        try:
            reader = pd.read_csv(self.path, **opts)
            for df in reader:
                a = {role: df[idx].to_numpy() for role, idx in self.cols.items()}
                if np.isnan(df.to_numpy()).any():
                    bad = int(np.argmax(np.isnan(df.to_numpy()).any(axis=1)))
                    raise EsuavError(f"data row {row0 + bad}: missing or non-numeric value", path=path)
                x = validate.int_column(a["x"], field="column x, data", lo=0, hi=65535, row0=row0, path=path)
                y = validate.int_column(a["y"], field="column y, data", lo=0, hi=65535, row0=row0, path=path)
                t = validate.time_column(a["t"], field="column t, data", scale=scale, row0=row0, path=path)
                validate.non_decreasing(t, prev=t_prev, field="column t, data", row0=row0, path=path)
                p = validate.polarity_column(a["p"], field="column p, data", row0=row0, path=path)
                ev = Events.from_arrays(x, y, t, p)
                if geo is not None and ev.size and (int(ev.x.max()) >= geo[0] or int(ev.y.max()) >= geo[1]):
                    bad = int(np.argmax((ev.x >= geo[0]) | (ev.y >= geo[1])))
                    raise EsuavError(f"data row {row0 + bad}: event at x={int(ev.x[bad])}, y={int(ev.y[bad])} "
                                     f"lies outside the {geo[0]}x{geo[1]} sensor", path=path)
                if t.size:
                    t_prev = int(t[-1])
                row0 += ev.size
                yield ev
        except (ValueError, pd.errors.ParserError, OverflowError, UnicodeDecodeError) as e:
            msg = str(e).splitlines()[0] if str(e) else e.__class__.__name__
            raise EsuavError(f"unreadable CSV ({msg})", path=self.path) from None

    def _header_rows(self) -> int:
        k = 0
        with open(self.path, "rb") as f:
            for raw in f:
                k += 1
                s = raw.strip()
                if s and not s.startswith(b"#"):
                    return k
        return k

    def chunks(self, chunk_size: int = DEFAULT_CHUNK) -> Iterator[Events]:
        return self._read(chunk_size, (self.info.width, self.info.height))


def _is_text(head: bytes, path: str) -> bool:
    if not head or b"\x00" in head:
        return False
    for raw in head.splitlines()[:5]:
        s = raw.strip()
        if not s or s.startswith(b"#"):
            continue
        if _NUM.match(s):
            return len(re.split(rb"[,\s]+", s)) >= 4
        try:
            s.decode("ascii")
        except UnicodeDecodeError:
            return False
        return bool(re.match(rb"^\s*[A-Za-z_\"]", s)) and len(re.split(rb"[,\s]+", s)) >= 4
    return False


register("csv", _is_text, lambda path, **o: TextRecording(path, **o))
for _order in ORDERS:
    register(f"csv-{_order}", lambda head, path: False,
             lambda path, _o=_order, **o: TextRecording(path, order=_o, **o))
