"""Handlers of ``esuav info`` and ``esuav convert`` (arguments: dataset/cli_parser.py)."""

from __future__ import annotations

import json
import os
import sys

import numpy as np

from dataset import options
from dataset.atomic import remove_stale_temporaries, report_removed
from dataset.errors import EsuavError
from dataset.numba_start import numba_start
from dataset.progress import progress
from dataset.readers import open_recording
from dataset.recording import DEFAULT_CHUNK
from dataset.scan import refuse_gap, scan


def _reader_options(args) -> dict:
    opts = {}
    if args.width is not None or args.height is not None:
        if args.width is None or args.height is None or not (0 < args.width <= 65535 and 0 < args.height <= 65535):
            raise EsuavError("--width and --height must be given together, as whole numbers 1..65535")
        opts.update(width=args.width, height=args.height)
    if getattr(args, "time_unit", None):
        opts["time_unit"] = args.time_unit
    return opts


def _gap_note(gap, t_start, max_gap_s: float) -> str | None:
    if gap is None or gap[0] <= max_gap_s * 1e6:
        return None
    from dataset.eventfile import describe_gap

    return describe_gap(gap[0], gap[1], gap[2], t_start) + " (accepted: --allow-gaps)"


def cmd_info(args) -> int:
    with numba_start():  # Numba's start-up without scipy.linalg or its compiler (dataset/numba_start.py)
        return _info(args)


def cmd_convert(args) -> int:
    with numba_start():
        return _convert(args)


def _info(args) -> int:
    limit = options.max_gap_us(args)
    rec = open_recording(args.file, format=args.format, **_reader_options(args))
    info = rec.info
    gap = None
    if info.n_events is not None and info.t_start_us is not None:
        n, t0, t1 = info.n_events, info.t_start_us, info.t_end_us
        if hasattr(rec, "largest_gap"):  # event files: from the time index, without reading the events
            gap = rec.largest_gap()
            if limit is not None and gap is not None and gap[0] > limit:
                refuse_gap(gap, t0, limit, info.source)
    else:
        from dataset.summary import SCAN_CHUNK

        s = scan(rec, SCAN_CHUNK, show_progress=None, max_gap_us=limit)  # a bar only on a terminal
        n, t0, t1, gap = s["n_events"], s["t_start_us"], s["t_end_us"], s["largest_gap"]
    duration = (t1 - t0) / 1e6 if n else 0.0
    out = {
        "file": info.source,
        "format": info.format,
        "width": info.width,
        "height": info.height,
        "events": n,
        "t_start_us": t0,
        "t_end_us": t1,
        "duration_s": duration,
        "rate_ev_per_s": (n / duration) if duration > 0 else None,
    }
    if gap is not None:
        out["largest_gap_us"] = gap[0]
    stats = getattr(rec, "stats", None)
    if stats:  # decoder counters (RAW / DAT): TIME_LOW back-steps, events clamped to the running max t
        out.update(stats)
    if getattr(rec, "label_names", ()):
        out["labels"] = list(rec.label_names)
    note = _gap_note(gap, t0, args.max_gap_s)
    if note:
        print(f"esuav info: note: {note}", file=sys.stderr)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:>14}: {v}")
    return 0


def _fixed_mmap_threshold() -> None:
    """Pins glibc's mmap threshold at 1 MiB so large chunk buffers are mmapped and returned to the OS when
    freed. By default the threshold grows after the first large free, and the mix of chunk-sized arrays and
    HDF5's per-chunk compression buffers then fragments the heap: peak RSS crept up with file length (about
    +50 MiB from 10 to 40 chunks); pinned, it stays flat (docs/formats.md). No-op off glibc."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 1 << 20)  # M_MMAP_THRESHOLD
    except (OSError, AttributeError):
        pass


def _convert(args) -> int:
    from dataset.eventfile import EventFileWriter, TimeGapError  # h5py: not needed by ``info`` of a RAW file

    _fixed_mmap_threshold()
    options.count(args.chunk, "--chunk")
    limit = options.max_gap_us(args)
    if os.path.abspath(args.input) == os.path.abspath(args.output):
        raise EsuavError("output would overwrite the input", path=args.output)
    out_dir = os.path.dirname(os.path.abspath(args.output))
    report_removed("convert", remove_stale_temporaries(out_dir))
    rec = open_recording(args.input, format=args.format, **_reader_options(args))
    info = rec.info
    compression = None if args.compression == "none" else args.compression
    attrs = {"source": os.path.basename(info.source), "source_format": info.format}
    labels = tuple(getattr(rec, "label_names", ()))
    with EventFileWriter(args.output, width=info.width, height=info.height, compression=compression,
                         labels=labels, attrs=attrs, max_gap_us=limit) as w:
        try:
            if labels:  # labelled inputs (event files, EV-UAV npz): the label arrays travel with the events
                for chunk, lab in rec.chunks_with_labels(args.chunk):
                    w.append(chunk, **lab)
            else:
                for chunk in progress(rec.chunks(args.chunk), rec, desc="convert"):
                    w.append(chunk)
        except TimeGapError as e:
            raise EsuavError(f"{e}; pass --allow-gaps to accept it, or raise --max-gap-s", path=args.input) from None
        except EsuavError as e:
            if e.path is None:  # the writer's checks: name the input they concern
                raise EsuavError(str(e), path=args.input) from None
            raise
        if w.n == 0:
            raise EsuavError("recording holds no events", path=args.input)
        for name, cols in (getattr(rec, "tables", None) or {}).items():
            w.add_table(name, cols)
    stats = getattr(rec, "stats", None) or {}
    note = ""
    if stats.get("events_clamped"):
        note = (f" ({stats['events_clamped']} events had t below the running maximum and were clamped to it; "
                f"largest time back-step {stats['max_backstep_us']} us)")
    gap_note = _gap_note(w.largest_gap, w.t_first, args.max_gap_s)
    if gap_note:
        print(f"esuav convert: note: {gap_note}", file=sys.stderr)
    print(f"wrote {w.n} events to {args.output}{note}")
    return 0
